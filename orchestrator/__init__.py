"""Campaign configuration, the closed loop, the optimiser, storage, CLI and reports.

Import-light on purpose: ``tentacle results ...`` must start without torch, so nothing here
imports botorch or torch at module level.
"""

__version__ = "0.1.0"
