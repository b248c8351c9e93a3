"""The dashboard (``tentacle serve``): the Starlette app, its pages, JSON API and figures.

``app`` builds the application and its routes; ``documents`` the JSON documents the pages
poll (the CLI's ``--json`` documents, from the same store views); ``figures`` the plot data
(the same that ``orchestrator.reports.write`` prepares for the matplotlib figures);
``readonly`` opens the results database for reading only; ``security`` the access rules
(loopback or a token, GET only). Nothing here writes to the database.
"""
