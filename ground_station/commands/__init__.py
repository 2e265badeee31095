"""Sub-commands of ``flotilla``: one module each, found automatically.

A command module defines:

``NAME``            the sub-command word (``"design"``),
``HELP``            one line for ``flotilla --help``,
``DESCRIPTION``     optional longer text for ``flotilla NAME --help``,
``add_arguments(parser)``  to declare its options,
``run(args) -> int``       the exit status.

Modules whose name starts with ``_`` are helpers, not commands.
"""
