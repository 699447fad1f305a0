"""Compilation settings shared by the hot kernels.

``FASTMATH`` lets LLVM fuse multiply-adds and use reciprocals (measured ~15-20 % on the
pair loop). It keeps IEEE handling of NaN and infinities (no ``nnan``/``ninf``), so a
blown-up state is still detected, and results stay bit-for-bit reproducible on one
machine (restarts are exact); they may differ in the last bits between CPUs with and
without FMA.
"""

FASTMATH = {"contract", "arcp", "nsz"}
