"""What the terminal shows: the live campaign panel, tables that fit, numbers people read.

``display`` is the live panel of a run; ``terminal`` the rich console every command prints
through (user text escaped); ``table_fit`` fits a table to the console's width;
``number_format`` prints numbers with a few significant digits; ``cli_help`` makes every
command's ``--help`` readable.
"""
