"""Assessment of contact-force series: the EN 50318 figures, the standards and criteria sets (data files in data/), the evaluation of a run, text tables."""
