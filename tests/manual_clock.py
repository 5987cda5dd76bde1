"""A clock the test sets by hand (for code that takes a ``clock() -> seconds`` callable)."""


class ManualClock:
    """Returns ``t`` [s] until the test changes it.

    Args:
        start_s: The first reading [s].
    """

    def __init__(self, start_s: float = 100.0) -> None:
        self.t = start_s

    def __call__(self) -> float:
        return self.t
