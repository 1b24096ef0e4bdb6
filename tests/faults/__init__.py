"""The fault-injection suite: a whole stack the tests start and kill (see ``stack.py``) and the
fault matrix (``cases.py``), run by ``test_faults.py`` and by ``benchmarks/faults.py``."""
