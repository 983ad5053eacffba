"""elastocal: the application on top of the libraries.

The libraries point down (``calib`` at the bottom; ``vision`` and ``handeye`` on calib;
``synthetic_images`` on calib and vision's formats; ``pipeline`` on all of them). This
package is the only one that knows them all, and nothing imports it:

- ``cli``: the ``elastocal`` command (also ``python -m elastocal``), built from
  ``cli.COMMANDS`` (command name -> module);
- ``commands/``: one module per command (argparse lives only there);
- ``papersim``: the paper's simulation study (Section 5; it needs the simulator's truth);
- ``worlds/``: the simulated worlds and data loaders that tests and benchmarks share.
"""
