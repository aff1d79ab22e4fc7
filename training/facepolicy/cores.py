"""Sharing the CPU cores politely."""
import os


def passive_omp_wait() -> None:
    """Spinning OpenMP threads collapse when another process shares the cores (measured: 0.5 s ->
    8.4 s per training step on 2 busy cores); passive waiting costs nothing when the cores are free.
    Call before torch is imported."""
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
