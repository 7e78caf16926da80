"""The generic fixed-step co-simulation engine: Master, computed inputs, observers, the fmpy slave wrapper."""
