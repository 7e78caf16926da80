"""Input files of the master: scenario TOML files (validated into dataclasses), their dotted-key
overrides (--set, studies) and a TOML writer."""
