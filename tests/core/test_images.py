"""Image and cache files: modes under the umask (read by os.stat)."""
import os
import stat

import numpy as np
import pytest

from hair_lookdev.precompute import cache, images


@pytest.fixture(params=[0o022, 0o002], ids=["umask022", "umask002"])
def umask(request):
    previous = os.umask(request.param)
    yield request.param
    os.umask(previous)


def mode(path):
    return oct(stat.S_IMODE(os.stat(path).st_mode))


@pytest.mark.parametrize("existing", [None, 0o600, 0o644])
def test_atomic_writes_honour_the_umask(tmp_path, umask, existing):
    """A new file, or one written over a 0600 or 0644 file, gets 0666 less the umask, as open() gives a
    new file (mkstemp's 0600 made frames, presets and caches unreadable on a shared farm)."""
    for name, write in (("bytes.json", lambda p: cache.write_bytes_atomic(p, b"{}")),
                        ("frame.exr", lambda p: images.write_exr(p, {"": np.zeros((2, 3, 4), np.float32)}))):
        path = str(tmp_path / name)
        if existing is not None:
            with open(path, "wb"):
                pass
            os.chmod(path, existing)
        write(path)
        assert mode(path) == oct(0o666 & ~umask), name
    assert sorted(os.listdir(tmp_path)) == ["bytes.json", "frame.exr"]
