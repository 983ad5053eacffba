"""elastocal: the application on top of the libraries.

The libraries point down (``calib`` at the bottom; ``vision`` and ``handeye`` on calib;
``synthetic_images`` on calib and vision's formats; ``pipeline`` on all of them). This
package is the only one that knows them all: the ``elastocal`` command
(:mod:`elastocal.cli`), the commands that chain packages (``handeye``/``poses``, which run
vision when no camera poses are given; ``run``/``demo``) and the paper's simulation study
(:mod:`elastocal.papersim`, which needs the simulator's truth). Nothing imports it.
"""
