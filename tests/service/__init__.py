"""Tests of the application layer ``service``: the command line, study specs, the REST API."""
