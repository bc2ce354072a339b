"""compat.fix_numba_inline_copies: numba < 0.59's inliner with each block's IR copied once.

The fix hands numba 0.56 (Debian 12) the copy that numba 0.59 makes; it must still be a deep
copy (the inliner renames and relabels the copy in place, the original must not change) and
kernels built of nested ``inline="always"`` helpers must compute what their Python source
computes.
"""

import numba
import numpy as np
import pytest
from numba.core import compiler, inline_closurecall

from fenicsx_drape import compat


def _nested(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b + 1.0
    return s, s * s


def test_installed_exactly_where_numba_needs_it():
    """On numba < 0.59 the inliner's ``copy`` is the per-block copy, on ≥ 0.59 numba's own."""
    assert compat.fix_numba_inline_copies() == (compat.NUMBA_VERSION < (0, 59))
    if compat.NUMBA_VERSION < (0, 59):
        assert isinstance(inline_closurecall.copy, compat._BlockMemoDeepcopy)
    else:
        assert not isinstance(inline_closurecall.copy, compat._BlockMemoDeepcopy)


def test_block_then_statement_copies_are_deep_and_equal_to_the_original():
    """Copying a block and then each of its statements (numba 0.56's ``copy_ir``) gives new
    statements that print as the originals, hold new variables, and leave the original IR as it
    was when the copies are renamed."""
    func_ir = compiler.run_frontend(_nested)
    before = {label: [str(s) for s in blk.body] for label, blk in func_ir.blocks.items()}
    shim = compat._BlockMemoDeepcopy()
    for label, blk in func_ir.blocks.items():
        new_block = shim.deepcopy(blk)
        copies = [shim.deepcopy(stmt) for stmt in blk.body]
        assert len(copies) == len(blk.body) == len(new_block.body)
        for orig, cp in zip(blk.body, copies):
            assert cp is not orig
            assert str(cp) == str(orig)
            for v_orig, v_cp in zip(orig.list_vars(), cp.list_vars()):
                assert v_cp is not v_orig and v_cp.name == v_orig.name
        for v_cp in {id(v): v for cp in copies for v in cp.list_vars()}.values():
            v_cp.name = v_cp.name + "_renamed"
        assert all("_renamed" in str(cp) for cp in copies if cp.list_vars())
    after = {label: [str(s) for s in blk.body] for label, blk in func_ir.blocks.items()}
    assert after == before
    # anything that is not a statement of the last block copied: an ordinary deep copy
    x = [np.zeros(2), {"a": [1.0]}]
    y = shim.deepcopy(x)
    assert y is not x and y[1] is not x[1] and y[1] == x[1]


@numba.njit(inline="always")
def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@numba.njit(inline="always")
def _unit_normal(a, b):
    c = _cross(a, b)
    i = 1.0 / np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
    return (c[0] * i, c[1] * i, c[2] * i), i


@numba.njit(inline="always")
def _kink(a1, a2, b1, b2):
    n, _ = _unit_normal(a1, a2)
    m, _ = _unit_normal(b1, b2)
    t = _cross(n, m)
    return np.arctan2(np.sqrt(t[0] ** 2 + t[1] ** 2 + t[2] ** 2),
                      n[0] * m[0] + n[1] * m[1] + n[2] * m[2]), n, m


@numba.njit
def _kinks(pts, out):
    for j in range(pts.shape[0]):
        p = pts[j]
        th, n, m = _kink((p[0], p[1], p[2]), (p[3], p[4], p[5]),
                         (p[6], p[7], p[8]), (p[9], p[10], p[11]))
        out[j, 0] = th
        out[j, 1:4] = n
        out[j, 4:7] = m


@pytest.mark.parametrize("seed", [0, 1])
def test_nested_inlined_helpers_compute_what_python_computes(seed):
    """A loop over helpers inlined two levels deep (compiled with the fix in place on numba
    < 0.59) against the same kink angle and normals computed with numpy's cross products."""
    pts = np.random.default_rng(seed).normal(size=(50, 12))
    out = np.empty((50, 7))
    _kinks(pts, out)
    ref = np.empty((50, 7))
    for j, p in enumerate(pts):
        n = np.cross(p[0:3], p[3:6])
        n /= np.linalg.norm(n)
        m = np.cross(p[6:9], p[9:12])
        m /= np.linalg.norm(m)
        ref[j] = [np.arctan2(np.linalg.norm(np.cross(n, m)), n @ m), *n, *m]
    assert np.allclose(out, ref, rtol=1e-12, atol=1e-14)
