"""Reading the rig and scenario files: strict TOML, every error naming file, key and allowed range."""
