import os
import stat

import pytest

from masslift.fileio import atomic_directory, atomic_write_bytes, atomic_write_json, read_json


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def test_atomic_write_replaces_and_gets_normal_permissions(tmp_path):
    path = tmp_path / "sub" / "f.bin"
    atomic_write_bytes(path, b"one")
    atomic_write_bytes(path, b"two", fsync=False)
    assert path.read_bytes() == b"two"
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~_umask()  # not mkstemp's 0600
    assert [p.name for p in path.parent.iterdir()] == ["f.bin"]  # no temporary left


def test_failed_write_keeps_the_old_file(tmp_path):
    path = tmp_path / "f.json"
    atomic_write_json(path, {"a": 1})
    with pytest.raises(TypeError):
        atomic_write_json(path, {"a": object()})  # fails while encoding: nothing is replaced
    assert read_json(path) == {"a": 1}
    with pytest.raises(ValueError, match="f.json: invalid JSON"):
        path.write_text("{")
        read_json(path)


def test_atomic_directory_publishes_only_on_success(tmp_path):
    final = tmp_path / "obj"
    with atomic_directory(final) as tmp:
        (tmp / "a.txt").write_text("x")
    assert (final / "a.txt").read_text() == "x"
    assert stat.S_IMODE(final.stat().st_mode) == 0o777 & ~_umask()  # not mkdtemp's 0700
    with pytest.raises(RuntimeError), atomic_directory(final) as tmp:
        (tmp / "b.txt").write_text("y")
        raise RuntimeError("killed midway")
    assert sorted(p.name for p in final.iterdir()) == ["a.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["obj"]  # the scratch folder is gone


def test_atomic_directory_replaces_an_older_folder_and_makes_missing_parents(tmp_path):
    final = tmp_path / "a" / "b" / "obj"
    for content in ("old", "new"):
        with atomic_directory(final) as tmp:
            (tmp / f"{content}.txt").write_text(content)
    assert [p.name for p in final.iterdir()] == ["new.txt"]
    assert sorted(p.name for p in final.parent.iterdir()) == ["obj"]  # no scratch left
    # A scratch folder a killed process left under the name this one would use.
    import os

    import masslift.fileio as fileio

    number = next(fileio._SCRATCH_NUMBERS) + 1
    stale = final.parent / f".obj.{os.getpid()}.{number}.tmp"
    stale.mkdir()
    with atomic_directory(final) as tmp:
        assert tmp != stale
        (tmp / "x.txt").write_text("x")
    assert [p.name for p in final.iterdir()] == ["x.txt"] and stale.exists()
