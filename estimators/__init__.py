"""Shape models, metrics, and the frozen LSTM shape estimator.

Never imports ``drivers`` or ``orchestrator``. Torch is imported only by the LSTM modules.
"""
