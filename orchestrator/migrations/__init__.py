"""Alembic migrations of the results database (run through orchestrator.store.schema)."""
