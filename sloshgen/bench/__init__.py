"""Benchmarks that ship with the package: sloshgen's kernels against Pinocchio, MuJoCo and PyDy
(``sloshgen bench``); the peers are the optional ``bench`` extra."""
