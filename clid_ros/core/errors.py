"""Exceptions of the numerical core; each message names the offending input."""


class ClidError(Exception):
    """Base class of every error raised on purpose by clid_ros."""


class ModelError(ClidError, ValueError):
    """An impossible model or controller: wrong orders, non-monic A, non-finite coefficients."""


class ParameterError(ClidError, ValueError):
    """A setting outside its valid range (forgetting factor, gain, horizon, amplitude …)."""


class DataError(ClidError, ValueError):
    """Input data that cannot be used: missing column, non-numeric cell, wrong length."""
