"""compat's two numba fixes.

- fix_numba_inline_copies: numba < 0.59's inliner with each block's IR copied once. The fix
  hands numba 0.56 (Debian 12) the copy that numba 0.59 makes; it must still be a deep copy (the
  inliner renames and relabels the copy in place, the original must not change) and kernels
  built of nested ``inline="always"`` helpers must compute what their Python source computes.
- lock_numba_cache_saves: two processes that save one function's cache entries for two
  signatures at the same time must leave an index that gives each signature its own code.
"""

import json
import os
import subprocess
import sys
import textwrap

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


# --- numba's cache saved by two processes at once --------------------------------------------

_RACE_MODULE = """
import numba

@numba.njit(cache=True)
def weighted_sum(a):
    s = a[0]
    for i in range(1, a.shape[0]):
        s += (i + 1) * a[i]
    return s
"""

# One saver: compiles weighted_sum for int32 or float64 arrays and saves it to the cache, after
# making sure the other saver has entered numba's save too. At the index read inside the save
# it marks "loaded" and waits until the other saver has also read its index, or has been in
# the save for 1 s without reading it (it is waiting for the lock). Without a lock both read
# the index before either writes: the race numba leaves open.
_SAVER = """
import os, sys, time
mod_dir, kind, locked, me, other = sys.argv[1:6]
sys.path.insert(0, mod_dir)
import numpy as np
import numba.core.caching as caching
if locked == "1":
    import fenicsx_drape.compat                         # installs the locked save
save, load_index = caching.IndexDataCacheFile.save, caching.IndexDataCacheFile._load_index
saving = [False]

def marked_save(self, key, data):
    open(me + ".saving", "w").close()
    t0 = time.time()
    while not os.path.exists(other + ".saving") and time.time() - t0 < 60:
        time.sleep(0.005)
    saving[0] = True
    try:
        return save(self, key, data)
    finally:
        saving[0] = False

def marked_load_index(self):
    out = load_index(self)
    if saving[0]:
        open(me + ".loaded", "w").close()
        t0 = time.time()
        while not os.path.exists(other + ".loaded") and time.time() - t0 < 1.0:
            time.sleep(0.005)
    return out

caching.IndexDataCacheFile.save = marked_save
caching.IndexDataCacheFile._load_index = marked_load_index
import race_module
a = np.arange(1, 6, dtype=np.int32) if kind == "int32" else np.linspace(0.5, 2.5, 5)
print(race_module.weighted_sum(a))
"""

_READER = """
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy as np
import race_module
f = race_module.weighted_sum
out = {"int32": int(f(np.arange(1, 6, dtype=np.int32))),
       "float64": float(f(np.linspace(0.5, 2.5, 5)))}
out["hits"] = sum(f.stats.cache_hits.values())
print(json.dumps(out))
"""


def _save_concurrently(tmp_path, locked: bool) -> dict:
    """Two savers at once (int32 and float64), then a fresh process that loads both."""
    mod_dir = tmp_path / ("locked" if locked else "numba")
    mod_dir.mkdir()
    (mod_dir / "race_module.py").write_text(textwrap.dedent(_RACE_MODULE))
    env = dict(os.environ, NUMBA_CACHE_DIR="")
    env.pop("NUMBA_CACHE_DIR")
    marks = [str(mod_dir / "int32"), str(mod_dir / "float64")]
    savers = [subprocess.Popen([sys.executable, "-c", _SAVER, str(mod_dir), kind,
                                "1" if locked else "0", me, other], env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
              for kind, me, other in (("int32", marks[0], marks[1]),
                                      ("float64", marks[1], marks[0]))]
    for p in savers:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    r = subprocess.run([sys.executable, "-c", _READER, str(mod_dir)], env=env,
                       capture_output=True, text=True, timeout=300)
    return json.loads(r.stdout) if r.returncode == 0 else {"crashed": r.returncode}


def test_concurrent_cache_saves_give_each_signature_its_own_entry(tmp_path):
    """weighted_sum(a) = a₀ + Σᵢ (i+1) aᵢ: 1 + 2·2 + 3·3 + 4·4 + 5·5 = 55 for a = 1…5 and
    0.5 + 2·1 + 3·1.5 + 4·2 + 5·2.5 = 27.5 for a = 0.5…2.5. With the lock, both compiled in two
    processes at once, a third process loads both from the cache and gets both right. Without
    it (numba's own save under the same interleaving) the third process does not: one
    signature's entry is lost or holds the other's code."""
    assert numba.core.caching.IndexDataCacheFile.save is compat._locked_cache_save
    good = {"int32": 55, "float64": 27.5, "hits": 2}
    assert _save_concurrently(tmp_path, locked=True) == good
    assert _save_concurrently(tmp_path, locked=False) != good
