"""The command line: one module per command (``elastocal <command>``), mapped in
:data:`elastocal.cli.COMMANDS`. A command module only parses arguments, calls the public
API of the libraries and prints; shared option groups live in ``options``, ``inputs`` and
``argtypes``."""
