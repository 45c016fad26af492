"""The checkpoint error every checkpoint reader raises (ours and LeRobot's), in a module of
its own so that both formats' readers import it without importing each other."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used: missing, unreadable, or not matching its config."""
