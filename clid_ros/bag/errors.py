"""Errors of the recording layer (each message names the file and what is wrong)."""

from ..core.errors import ClidError


class BagError(ClidError):
    """A recording that cannot be read or written as asked."""
