"""The simulated rig: the digital twin and the firmware that speaks for it.

``twin`` is the physics of the tentacle in the tank (``physics``, ``plant``, ``servo``,
``sensors``; the materials' parameters in ``presets``) with its true metrics
(``twin_metrics``); ``protocol_sim`` is the firmware's wire protocol in Python (``sim://``) and
``protocol_simavr`` / ``simavr_process`` / ``cosim`` run the compiled firmware under simavr
against the same twin (``simavr://``), and ``robot`` / ``robot_plant`` / ``robot_cosim`` the
three-tentacle robot on either; ``fault_plan`` scripts link faults; ``dataset``,
``estimator_data`` and ``estimator_sweep`` make the estimator's training and test sets.
"""
