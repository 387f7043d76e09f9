"""The errors a recipe reports as one line instead of a traceback (``config.recipe``): a
user's mistake (a bad value, a damaged or foreign file) or a run gone non-finite.

They live here, below every other module, so the lowest module that raises one and the
recipe that reports it import the same class without importing each other. This module
imports nothing from ``cirl_trl``.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A config value that cannot work, with its key, its value and what is allowed."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used, with the file and what is wrong."""


class DatasetError(ValueError):
    """A data set path that cannot be used, with the file and what is wrong."""


class NumericalError(RuntimeError):
    """A NaN or an Inf in a loss, a gradient or an action, with the step and the term."""


RECIPE_ERRORS = (ConfigError, CheckpointError, DatasetError, NumericalError)
"""What a recipe exits on with one line; anything else propagates as a bug."""
