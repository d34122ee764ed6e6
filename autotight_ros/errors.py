"""The one base class of every exception the package raises on purpose.

Each specific error also derives from the builtin it always was (``ValueError`` for bad input,
``RuntimeError`` for a failed run), so ``except ValueError`` keeps working; ``except
AutotightError`` catches all of them.
"""


class AutotightError(Exception):
    """Base of the package's exceptions (bad input, bad files, failed set-up or run)."""
