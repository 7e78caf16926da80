"""Input files of the master: scenario TOML files (validated into dataclasses) and a TOML writer."""
