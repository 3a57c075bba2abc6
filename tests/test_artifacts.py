"""spl.runs.artifacts.NpyRowWriter: the bytes of a memmap filled the same way, without mapping the file;
and the 04 figure's mean images by range (integer sums) against an explicit accumulation."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spl.config import load_config
from spl.runs.atomic import NpyRowWriter
from spl.stages.pole_image.figures import mean_images_by_range


def _memmap_bytes(path, shape, dtype, writes) -> bytes:
    out = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=shape)
    for rows, block in writes:
        out[rows] = block
    out.flush()
    del out
    return path.read_bytes()


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 30),
    row_shape=st.tuples(st.integers(1, 5), st.integers(1, 7)),
    dtype=st.sampled_from([np.uint8, np.float32, np.int64]),
    data=st.data(),
)
def test_the_file_equals_a_memmap_filled_the_same_way(tmp_path_factory, n, row_shape, dtype, data):
    folder = tmp_path_factory.mktemp("npy")
    shape = (n, *row_shape)
    writes = []
    for _ in range(data.draw(st.integers(0, 4))):
        rows = sorted(data.draw(st.sets(st.integers(0, n - 1), min_size=1, max_size=n)))  # gaps included
        block = np.arange(len(rows) * int(np.prod(row_shape)), dtype=np.int64).reshape(len(rows), *row_shape)
        writes.append((np.array(rows), (block % 251 + 1).astype(dtype)))
    with NpyRowWriter(folder / "rows.npy", shape, dtype) as writer:
        for rows, block in writes:
            writer.write(rows, block)
    assert (folder / "rows.npy").read_bytes() == _memmap_bytes(folder / "map.npy", shape, dtype, writes)


def test_rows_never_written_read_as_zeros_and_the_array_loads(tmp_path):
    path = tmp_path / "a.npy"
    with NpyRowWriter(path, (5, 2, 3), np.uint8) as writer:
        writer.write(np.array([1, 3]), np.full((2, 2, 3), 7, np.uint8))
    loaded = np.load(path)
    assert loaded.shape == (5, 2, 3) and loaded.dtype == np.uint8
    assert (loaded[[1, 3]] == 7).all() and (loaded[[0, 2, 4]] == 0).all()


def test_a_block_of_the_wrong_shape_is_refused(tmp_path):
    with NpyRowWriter(tmp_path / "a.npy", (4, 2, 3), np.uint8) as writer:
        with pytest.raises(ValueError, match=r"block of shape \(2, 3, 2\) for 2 rows of \(2, 3\)"):
            writer.write(np.array([0, 1]), np.zeros((2, 3, 2), np.uint8))


def test_mean_images_by_range_equal_an_explicit_accumulation():
    rng = np.random.default_rng(3)
    images = rng.integers(0, 256, (300, 4, 6), dtype=np.uint8)
    ranges = rng.uniform(-1, 35, 300)  # some outside every bin
    bins = (0.0, 5.0, 10.0, 20.0, 30.0)
    means, counts = mean_images_by_range(images, ranges, bins, chunk=64)
    expected = np.zeros((4, 4, 6))
    n = np.zeros(4, int)
    for image, r in zip(images, ranges):
        for b in range(4):
            if bins[b] < r <= bins[b + 1]:
                expected[b] += image
                n[b] += 1
    assert counts.tolist() == n.tolist()
    np.testing.assert_array_equal(means, expected / np.maximum(n, 1)[:, None, None])


def test_a_retired_key_is_ignored_with_a_warning():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cfg = load_config("quick", overrides={"image.chunk_size": 4096})
    assert not hasattr(cfg.image, "chunk_size")
    assert any("image.chunk_size" in str(w.message) and "retired" in str(w.message) for w in caught)


def test_a_killed_command_leaves_no_temporary_file(tmp_path):
    # `kill` (SIGTERM) unwinds through the files being written, as Ctrl-C does
    import signal
    import subprocess
    import sys

    code = (
        "import os, signal, time\n"
        "from spl.app import cli\n"
        "from spl.runs.atomic import atomic_path\n"
        "cli.unwind_on_sigterm()\n"
        f"with atomic_path({str(tmp_path / 'big.npy')!r}) as tmp:\n"
        "    tmp.write_bytes(b'x' * 1000)\n"
        "    print('writing', flush=True)\n"
        "    time.sleep(60)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "writing"
    assert [p.name for p in tmp_path.iterdir()] == [f".big.npy.tmp-{child.pid}"]
    child.send_signal(signal.SIGTERM)
    assert child.wait(timeout=30) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


def test_a_forked_pool_under_the_sigterm_handler_still_terminates(tmp_path):
    # Pool.terminate SIGTERMs its forked workers; under the command's handler they must die at
    # once, not unwind into the pool's locks (a test once hung there)
    import subprocess
    import sys

    code = (
        "import multiprocessing, time\n"
        "from spl.app import cli\n"
        "cli.unwind_on_sigterm()\n"
        "with multiprocessing.get_context('fork').Pool(2) as pool:\n"
        "    print(pool.map(abs, [-1, -2]), flush=True)\n"
        "    time.sleep(0.5)\n"
        "print('terminated', flush=True)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=tmp_path)
    assert out.returncode == 0 and out.stdout.split() == ["[1,", "2]", "terminated"], out.stderr
