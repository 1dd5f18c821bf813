"""The GIL is released while the library computes; calls from several threads are safe and
give the results of one thread; memory stays flat over many calls."""

import threading
import time

import numpy as np

import binpick
from conftest import FANDISK, FIX, FRAME, strip_timing


def test_a_pick_from_a_second_thread_while_the_first_runs():
    p = binpick.Pipeline.from_cell(FANDISK / "cell.toml")
    want = strip_timing(p.pick(FRAME))
    results, errors = [None] * 4, []

    def work(i):
        try:
            results[i] = strip_timing(p.pick(FRAME))
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert all(r == want for r in results)


def test_python_runs_while_a_call_computes():
    # One long native call in a thread; this thread keeps counting. With the GIL held the
    # whole call, no tick could land strictly inside it.
    pts = np.random.default_rng(2).random((1_500_000, 3), dtype=np.float32)
    c = binpick.Cloud(pts)
    span = {}

    def long_call():
        span["start"] = time.perf_counter()
        binpick.statistical_outlier(c, k=30)
        span["end"] = time.perf_counter()

    ticks = []
    t = threading.Thread(target=long_call)
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    t.join()
    inside = [x for x in ticks if span["start"] + 0.01 < x < span["end"] - 0.01]
    assert span["end"] - span["start"] > 0.05
    assert len(inside) >= 5


def _rss_mb():
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    import os

    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_no_leak_over_1000_calls():
    c = binpick.read_cloud(FIX / "pcl" / "bun0.pcd")
    pts = np.random.default_rng(1).random((20_000, 3), dtype=np.float32)

    def once():
        v = binpick.voxel_grid(pts, leaf=0.05)
        _ = v.points.sum()
        n = binpick.estimate_normals(c, k=10)
        f = binpick.fpfh(n, radius=0.03)
        assert f.shape[1] == 33 and n.normals.shape[1] == 3
        try:
            binpick.voxel_grid(pts, leaf=-1.0)
        except binpick.InvalidInput:
            pass

    for _ in range(100):
        once()
    before = _rss_mb()
    for _ in range(1000):
        once()
    after = _rss_mb()
    # One pass allocates ~1 MB; a leak of it per call would add ~1 GB.
    assert after - before < 20, (before, after)


def test_no_leak_over_repeated_picks():
    p = binpick.Pipeline.from_cell(FANDISK / "cell.toml")
    f = binpick.Frame.load(FRAME)
    for _ in range(5):
        p.pick(f)
    before = _rss_mb()
    for _ in range(60):
        p.pick(f)
    assert _rss_mb() - before < 20


def test_one_thread_or_many_give_the_same_pose():
    import subprocess
    import sys
    import os

    code = ("import binpick, json; f = binpick.read_cloud; "
            "r = binpick.register(model=f('{a}'), scene=f('{b}'), voxel=0.01, seed=3); "
            "print(json.dumps(r.transform.tolist()))").format(
                a=FIX / "pcl" / "bun0.pcd", b=FIX / "pcl" / "bun4.pcd")
    outs = []
    for n in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=n)
        outs.append(subprocess.run([sys.executable, "-c", code], env=env, check=True,
                                   capture_output=True, text=True).stdout)
    assert outs[0] == outs[1]
