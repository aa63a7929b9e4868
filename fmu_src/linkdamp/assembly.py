"""Assembly of two-node frame elements (:mod:`linkdamp.element`) into model matrices.

A model DOF map gives, for each element, the model DOF of each of its six
local DOFs (u1, v1, theta1, u2, v2, theta2), or a negative number for a DOF
that is constrained (and dropped). :func:`scatter` sums the element matrices
into the model matrix (the finite-element assembly), :func:`embed` places
each element's matrix alone (for quantities that stay per element, such as
damping per Gauss-point loss factor or geometric stiffness per axial force).
"""
from __future__ import annotations

import numpy as np

__all__ = ["chain_dofs", "scatter", "embed"]


def chain_dofs(n_el: int, first: int = 0) -> np.ndarray:
    """DOF map of a chain of n_el elements, node i at DOFs first + 3 i .. first + 3 i + 2, shape (n_el, 6)."""
    return first + 3 * np.arange(n_el)[:, None] + np.arange(6)


def _pairs(dofs: np.ndarray, n: int):
    """Flat indices into (n, n) and a mask of the kept (unconstrained) entries, for each element."""
    dofs = np.asarray(dofs, dtype=int)
    keep = (dofs[:, :, None] >= 0) & (dofs[:, None, :] >= 0)          # (n_el, 6, 6)
    flat = dofs[:, :, None] * n + dofs[:, None, :]
    return flat, keep


def scatter(blocks: np.ndarray, dofs: np.ndarray, n: int) -> np.ndarray:
    """Sum of the element matrices blocks (n_el, 6, 6) at their DOFs dofs (n_el, 6): shape (n, n)."""
    blocks = np.broadcast_to(np.asarray(blocks, dtype=float), (len(dofs), 6, 6))
    flat, keep = _pairs(dofs, n)
    # a weighted bincount sums in the order of the entries, as np.add.at does, at a fraction of its cost
    return np.bincount(flat[keep], weights=blocks[keep], minlength=n * n).reshape(n, n)


def embed(blocks: np.ndarray, dofs: np.ndarray, n: int) -> np.ndarray:
    """Each element matrix alone in an (n, n) matrix: blocks (n_el, ..., 6, 6) -> (n_el, ..., n, n)."""
    blocks = np.asarray(blocks, dtype=float)
    n_el = len(dofs)
    lead = blocks.shape[1:-2]
    flat, keep = _pairs(dofs, n)
    out = np.zeros((n_el,) + lead + (n * n,))
    for e in range(n_el):
        out[e][..., flat[e][keep[e]]] = blocks[e][..., keep[e]]
    return out.reshape((n_el,) + lead + (n, n))
