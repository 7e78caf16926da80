"""Running a scenario: the checks before a run, the co-simulation through the FMUs and the monolithic reference."""
