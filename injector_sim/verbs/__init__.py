"""CLI verbs of ``python -m injector_sim``: each module has ``add_arguments`` and ``run``."""

import argparse


def comma_floats(text: str) -> list[float]:
    """argparse type of ``--widths 1e-3,2e-3``-style options: one or more numbers."""
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r}: expected comma-separated numbers') from None
    if not values:
        raise argparse.ArgumentTypeError('expected at least one value')
    return values
