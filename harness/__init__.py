"""The harness: everything that runs the pod rather than being the pod.

``hil-run`` (``harness.cli``), scenarios, the simulated and hybrid runs, sweeps, the run
summary, telemetry, the report and the run directory. Nothing in the deployable packages
(``hal``, ``chips``, ``bus``, ``drivers``, ``firmware``, ``sim_backend``, ``boards``) imports it.
"""
