"""tools: the `epmf` command and the commands that are no subsystem's own (bench, overlay, demo).

May import every layer (heavy ones lazily, inside a subcommand's run); nothing imports tools.
"""
