"""The error of bad user input, apart from bugs.

``python -m injector_sim`` reports an :class:`InputError` (and the model's
:class:`~injector_sim.model.params.ParameterError`, a missing file) in one line with exit code
2; any other exception is a bug and shows its traceback.
"""


class InputError(ValueError):
    """A value, option, file or data set given by the user that is not allowed or not usable."""
