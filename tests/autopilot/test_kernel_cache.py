"""The guard that keeps Numba's cache from running a kernel compiled against an older callee."""
from autopilot.kernel_cache import drop_stale_cache


def test_an_edit_of_a_called_file_drops_the_cached_kernels(tmp_path):
    """Numba would keep running a kernel's compiled callees from another file after that file changed."""
    module, callee, cache = tmp_path / "kernels.py", tmp_path / "model.py", tmp_path / "__pycache__"
    module.write_text("# kernels")
    callee.write_text("# v1")
    cached, other = cache / "kernels.law-10.py311.nbi", cache / "model.matvec-53.py311.nbi"
    assert drop_stale_cache(cache, "kernels", (module, callee))  # no stamp yet: whatever is cached is dropped
    cached.write_bytes(b"index")
    other.write_bytes(b"index")
    assert not drop_stale_cache(cache, "kernels", (module, callee)) and cached.exists()
    callee.write_text("# v2")
    assert drop_stale_cache(cache, "kernels", (module, callee)) and not cached.exists() and other.exists()
