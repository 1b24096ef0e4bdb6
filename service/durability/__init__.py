"""Durability analyses of finished runs and studies, on the service side.

Package map (import from the modules; this package imports none of them):

* ``defaults``: the defaults the command line and the API share (block duration, life);
* ``request``: the validated request (duty cycle, material, stress factors, required life,
  wear, Miner variants) and its errors;
* ``targets``: what an analysis reads — the target runs and their simulated points with stored
  tooth histories, the matching of duty points, submission of an analysis;
* ``report``: plain-data views of a solver :class:`~solver.durability.DurabilityStudy` (the
  damage table's rows, the JSON summary), shared by ``hypodyn durability`` and the worker;
* ``results``: the stored results read back — damage columns and units, plot series, the K_v
  map, the Parquet/CSV export with provenance.

The computation itself runs on a worker (``worker.durability_compute``); the lifecycle of an
analysis (queued → running → succeeded | failed | failed_resource) is
:mod:`service.lifecycle`.
"""
