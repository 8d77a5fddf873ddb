"""Errors caused by bad input: the CLI prints them as one line and exits with status 2."""


class RigInputError(Exception):
    """A file or value given to the rig is unusable. `source` names the file (or option)."""

    def __init__(self, source, problem):
        super().__init__(f"{source}: {problem}")
        self.source = str(source)
        self.problem = problem
