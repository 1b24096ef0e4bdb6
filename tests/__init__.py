"""The test suite of hypodyn (see tests/README.md)."""
