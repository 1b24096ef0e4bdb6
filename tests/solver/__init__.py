"""Tests of the numerical library ``solver``: physics, formats, validation, the golden master."""
