"""What a run asks of the machine, checked before it is taken: the particles' memory."""

from __future__ import annotations

from pfnav.io.tables import InputError


def machine_memory_bytes() -> float:
    """The machine's physical memory [bytes] (inf where the system does not say)."""
    import os

    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def check_particle_memory(n: int, bytes_each: float, what: str) -> None:
    """Refuse ``n`` particles of ``bytes_each`` [bytes] (states, covariances, the copies a
    resampling makes) when they would not fit in the machine's memory — before allocating,
    with the figures, rather than a MemoryError after minutes."""
    need = n * bytes_each
    have = machine_memory_bytes()
    if need > 0.8 * have:
        raise InputError(
            f"--particles {n}: the {what} would need about {need / 2**30:.1f} GiB, and this "
            f"machine has {have / 2**30:.1f} GiB: fewer particles"
        )
