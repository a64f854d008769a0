"""Studies over cellgrip and the planners: the command line, the paper's figures, the study harness."""


def load(store, study=None):
    """The trials of a study store as a pandas DataFrame (see :func:`studies.harness.load`)."""
    from studies.harness import load as _load

    return _load(store, study)
