"""What the tests share, in one place (as ``optuna.testing`` is for Optuna's tests).

- ``cli``: the ``tentacle`` CLI run in-process (``run``) and as a subprocess (``tentacle``,
  ``finished``, ``run_tentacle``, ``on_terminal``).
- ``campaign``: the campaign-file builder (``campaign_yaml``, ``write_campaign``) and the
  campaign database read back with Python's own ``sqlite3``.
- ``sim_rig``: the ``sim://`` rig beside its twin, and the sample-for-sample comparison.
- ``frames``: the CRC written out from its definition.
- ``alert_targets``: webhook targets that record, or trickle.
- ``workers``: campaign workers as subprocesses and their database read back.
- ``cosim``, ``dashboard``, ``estimator_data``, ``figure_data``, ``postgres``: the simavr
  co-simulation, a served dashboard, synthetic estimator data, stored recordings for the
  figure tests, a throwaway PostgreSQL server.

A test module imports from here, never from another ``test_*`` module
(``tests/test_test_layout.py`` checks).
"""
