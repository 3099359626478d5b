"""The benchmarks' error, apart from their heavy modules so that the command line can catch it cheaply."""


class DatasetError(ValueError):
    """A dataset folder that does not follow its README's format (the message names the file and what to
    fix), or an object asked for that it does not hold. The command lines answer it with exit code 2."""
