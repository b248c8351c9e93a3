"""One module per CLI command group; each defines ``app`` (a typer.Typer) or a command function.

Heavy imports (torch, botorch, cv2, matplotlib) go inside the command bodies, never at
module level, so that every command starts fast.
"""
