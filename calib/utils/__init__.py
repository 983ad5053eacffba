"""Infrastructure that every package of elastocal may use (it imports nothing of theirs).

Modules:

- ``errors``: user-facing exceptions (one line naming the file, row, column or parameter);
- ``fileio``: atomic writes and small readers; ``outputs``: where a command may write
  (never over a user's file);
- ``se3``: the one SE(3) toolkit (rotations, transforms, pose errors);
- ``threads``: BLAS thread limits; ``workers``: worker processes that stop with their
  command; ``lazy``: lazy re-exports for package ``__init__`` files;
- ``extras``: optional dependencies and the pip extra that brings each;
- ``plotting``: figures of identification results (PNG bytes, Agg renderer).
"""
