"""Defaults of a durability analysis, shared by ``hypodyn durability`` and the API."""

#: Default block duration of the default duty cycle, s (1 h).
DEFAULT_BLOCK_S = 3600.0
#: Default required life for the safety factors, h: a vehicle design life of about 3000 h
#: (docs/durability.md).
DEFAULT_REQUIRED_LIFE_H = 3000.0
