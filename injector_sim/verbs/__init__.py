"""CLI verbs of ``python -m injector_sim``: each module has ``add_arguments`` and ``run``."""
