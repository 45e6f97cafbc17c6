"""Stale compiled kernels are dropped when any source file that defines compiled functions changes
(numba's own cache=True looks at a function's own file only)."""

from motionbridge.kernel_cache import STAMP_NAME, drop_stale_kernel_caches


def _tree(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub" / "__pycache__").mkdir(parents=True)
    (pkg / "a.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x\n")
    (pkg / "sub" / "b.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef g(x):\n    return 2 * x\n")
    (pkg / "plain.py").write_text("X = 1\n")
    cache = pkg / "sub" / "__pycache__" / "b.g-3.py311.nbi"
    cache.write_text("index")
    return pkg, cache


def test_caches_from_before_a_stamp_are_dropped_and_a_stamp_written(tmp_path):
    pkg, cache = _tree(tmp_path)
    assert drop_stale_kernel_caches(pkg)
    assert not cache.exists() and (pkg / "__pycache__" / STAMP_NAME).is_file()


def test_unchanged_sources_keep_the_caches(tmp_path):
    pkg, cache = _tree(tmp_path)
    drop_stale_kernel_caches(pkg)
    cache.write_text("index")
    assert not drop_stale_kernel_caches(pkg)
    assert cache.exists()


def test_a_changed_kernel_source_drops_every_cache(tmp_path):
    pkg, cache = _tree(tmp_path)
    drop_stale_kernel_caches(pkg)
    cache.write_text("index")
    (pkg / "a.py").write_text((pkg / "a.py").read_text() + "\n@njit(cache=True)\ndef h(x):\n    return f(x)\n")
    assert drop_stale_kernel_caches(pkg)
    assert not cache.exists()


def test_a_change_outside_the_kernels_keeps_the_caches(tmp_path):
    pkg, cache = _tree(tmp_path)
    drop_stale_kernel_caches(pkg)
    cache.write_text("index")
    (pkg / "plain.py").write_text("X = 2\n")
    assert not drop_stale_kernel_caches(pkg)
    assert cache.exists()
