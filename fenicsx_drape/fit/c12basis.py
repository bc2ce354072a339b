r"""C12(|γ|) of the scene format as a linear combination of basis functions.

Both forms of ``C12`` in ``[material]`` (docs/scene-format.md) are linear in their parameters:

- polynomial of degree p, parameters c = (c₀, …, c_p):  C12(γ) = Σ_k c_k |γ|^k,
  ∫₀^γ C12 = sign γ Σ_k c_k |γ|^{k+1}/(k+1);
- table on nodes 0 = γ₀ < γ₁ < … < γ_n, parameters the values C_k at the nodes: C12 is
  piecewise linear between the nodes and constant beyond γ_n (as the law reads a table),
  C12(γ) = Σ_k C_k φ_k(|γ|) with the hat functions φ_k, and ∫₀^γ C12 = Σ_k C_k ∫₀^γ φ_k,
  integrated exactly (trapezoids on the linear pieces).

:meth:`C12Basis.values` and :meth:`C12Basis.integrals` return the matrices whose columns are
the basis functions and their integrals at given angles; a least-squares fit of any quantity
linear in ∫₀^γ C12 (the shear torque, the picture-frame force) is then linear.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class C12Basis:
    """``kind`` = "polynomial" (``degree``) or "table" (``nodes``, rad, starting at 0)."""

    kind: str
    degree: int = 4
    nodes: np.ndarray | None = None

    def __post_init__(self):
        if self.kind == "polynomial":
            if self.degree < 0:
                raise ValueError(f"polynomial degree must be >= 0, got {self.degree}")
        elif self.kind == "table":
            g = np.asarray(self.nodes, dtype=float)
            if g.ndim != 1 or g.size < 2 or g[0] != 0.0 or np.any(np.diff(g) <= 0.0):
                raise ValueError("table nodes must start at 0 and increase strictly, >= 2 nodes")
            self.nodes = g
        else:
            raise ValueError(f"C12 basis kind must be 'polynomial' or 'table', got {self.kind!r}")

    @property
    def size(self) -> int:
        """Number of parameters."""
        return self.degree + 1 if self.kind == "polynomial" else self.nodes.size

    def values(self, gamma) -> np.ndarray:
        """(m, size) matrix: basis functions at |γ|, so that C12(γ) = values(γ) @ params."""
        a = np.abs(np.atleast_1d(np.asarray(gamma, dtype=float)))
        if self.kind == "polynomial":
            return a[:, None] ** np.arange(self.size)[None, :]
        return self._hats(a)

    def integrals(self, gamma) -> np.ndarray:
        """(m, size) matrix: ∫₀^γ of the basis functions (odd in γ), so that
        ∫₀^γ C12 = integrals(γ) @ params."""
        g = np.atleast_1d(np.asarray(gamma, dtype=float))
        a = np.abs(g)
        if self.kind == "polynomial":
            k = np.arange(self.size)[None, :]
            out = a[:, None] ** (k + 1) / (k + 1)
        else:
            nodes = self.nodes
            eye = np.eye(nodes.size)
            # ∫₀^{γ_j} φ at the nodes: trapezoids of the unit vectors
            cum = np.vstack([np.zeros(nodes.size),
                             np.cumsum(0.5 * np.diff(nodes)[:, None] * (eye[1:] + eye[:-1]), axis=0)])
            j = np.clip(np.searchsorted(nodes, a, side="right") - 1, 0, nodes.size - 1)
            inside = a <= nodes[-1]
            out = cum[j] + 0.5 * (a - nodes[j])[:, None] * (eye[j] + self._hats(a))
            out[~inside] = cum[-1] + (a[~inside] - nodes[-1])[:, None] * eye[-1]
        return np.sign(g)[:, None] * out

    def _hats(self, a):
        """Hat functions φ_k(a) on the nodes, φ_n = 1 beyond the last node."""
        nodes = self.nodes
        a = np.clip(a, 0.0, nodes[-1])
        j = np.clip(np.searchsorted(nodes, a, side="right") - 1, 0, nodes.size - 2)
        w = (a - nodes[j]) / (nodes[j + 1] - nodes[j])
        out = np.zeros((a.size, nodes.size))
        rows = np.arange(a.size)
        out[rows, j] = 1.0 - w
        out[rows, j + 1] += w
        return out

    def toml_value(self, params, digits=6) -> str:
        """The right-hand side of ``C12 = …`` in a scene file."""
        p = np.asarray(params, dtype=float)
        if self.kind == "polynomial":
            return "[" + ", ".join(f"{c:.{digits}g}" for c in p) + "]"
        rows = ", ".join(f"[{g:.{digits}g}, {c:.{digits}g}]" for g, c in zip(self.nodes, p))
        return "{ table = [" + rows + "] }"
