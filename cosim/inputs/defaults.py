"""The [analysis] defaults of a scenario, in a module of their own that imports nothing, so that
the command line's help can name them without importing the scenario reader (numpy and the
cores, ~0.3 s): ``modalcat study`` starts its workers' fork server first."""

DEFAULT_ANALYSIS_START_M = 240.0   # [m] spans 5-6 of the built-in 10 x 60 m section
DEFAULT_ANALYSIS_END_M = 360.0     # [m]
DEFAULT_LOWPASS_HZ = 20.0          # [Hz] EN 50318 low-pass cut-off of the contact force
