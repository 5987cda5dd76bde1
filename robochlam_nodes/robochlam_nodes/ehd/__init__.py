"""Elastohydrodynamics of an angle-actuated elastic tail in resistive-force theory.

ROS-free science (numpy/scipy only). The scene records live in :mod:`.scene`, the common result
record in :mod:`.prediction`, the solvers in :mod:`.linear`, :mod:`.linear_fd` and
:mod:`.nonlinear`, and the method table with ``auto`` selection in :mod:`.methods`.
"""
