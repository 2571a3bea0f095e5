"""The one YAML config every subcommand shares: schema (pydantic) and loader."""

from flamectl.config.loader import DEFAULT_CONFIG, config_to_yaml, find_config, load_config
from flamectl.config.schema import Config

__all__ = ["DEFAULT_CONFIG", "Config", "config_to_yaml", "find_config", "load_config"]
