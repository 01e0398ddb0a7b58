"""The top floor: the ``slass`` command, which dispatches to every floor below it."""
