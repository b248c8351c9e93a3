"""A campaign run: the loop, where its next trial comes from, and the rig's life in it.

``runner`` (``tentacle run``/``resume``) and ``worker`` (``tentacle run --worker``, one of
several rigs) are the entry points; both drive the one loop in ``loop``, each with its
source of the next trial (``trial_sources``: the proposer, or a claim). The parts, one job
each: ``setup`` builds the proposer, rig, estimator and plan; ``opening`` creates or resumes
the campaign in the store; ``slots`` reduces the stored attempts to the loop's state;
``plan`` is a trial as data with its one interpreter; ``trial_measure`` measures one trial and
settles its status; ``rig_session`` connects, reconnects and parks; ``interrupts`` turns
Ctrl-C/SIGTERM into stops; ``worker_choice``, ``worker_rig`` and ``cross_check`` are what a
worker adds (a claimed trial, its rig's overrides, re-measuring another rig's setting);
``approval_gate`` holds a proposal until a researcher approves it (``optimiser.approve``);
``estimator_choice`` and ``twi_definition`` keep a resumed campaign scoring as it began.
"""
