"""What a campaign's results become: tables, figures, exports and comparisons.

``write`` writes a campaign's report files (``results plot``); ``figures`` draws the paper's
figures, ``modes`` the per-mode panels, ``figure_style`` the journal sizes every figure uses;
``tables`` the terminal tables of trials, best and workers; ``export`` the CSV/Parquet files;
``compare`` and ``compare_figure`` set campaigns side by side (``results compare``);
``rig_agreement`` measures how far several rigs agree (``results rigs``); ``files`` names the
files a report writes. Nothing here writes to the results database.
"""
