"""Sub-commands (placeholder until their issue lands)."""


def register(commands) -> None:
    pass
