"""Errors of the bag layer."""


class BagError(RuntimeError):
    """A bag cannot be written or read; the message names the file and the reason."""

    def __init__(self, path: str, why: str) -> None:
        self.path = path
        self.why = why
        super().__init__(f'{path}: {why}')
