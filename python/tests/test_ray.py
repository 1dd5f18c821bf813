"""binpick.ray on a local Ray cluster of two worker nodes on 127.0.0.1 (started and stopped
here, within a time limit): sharded rendering gives one run's bytes, sharded evaluation one
run's totals, a failing task is retried once and then reported naming its shard.

Ray is required where BINPICK_TEST_RAY=1 (scripts/python-test.sh installs it); elsewhere
these tests are skipped when it is not installed."""

import hashlib
import os
import signal
import sys

import pytest

# Everything on the loopback interface: Ray otherwise advertises the machine's address, and
# reads this once, at import.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
if os.environ.get("BINPICK_TEST_RAY"):
    import ray  # noqa: F401  (must be there)
else:
    ray = pytest.importorskip("ray")

import binpick
import binpick.ray as bray
from conftest import FIX, strip_timing

MESH = FIX / "meshes" / "fandisk.obj"
OPTS = dict(meshes=[MESH], mesh_scale=0.02, seed=4, objects=4, width=128, height=96)
LIMIT_S = 300


def _tree(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def _timeout(signum, frame):
    raise TimeoutError(f"the Ray tests took more than {LIMIT_S} s")


@pytest.fixture(scope="module")
def cluster():
    """A head and a second node, one CPU each, on 127.0.0.1; torn down after the module."""
    from ray.cluster_utils import Cluster

    old = signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(LIMIT_S)
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    c.add_node(num_cpus=1)
    try:
        ray.init(address=c.address, log_to_driver=False)
        c.wait_for_nodes()
        yield c
    finally:
        ray.shutdown()
        c.shutdown()
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_the_cluster_has_two_nodes(cluster):
    nodes = [n for n in ray.nodes() if n["Alive"]]
    assert [n["NodeManagerAddress"] for n in nodes] == ["127.0.0.1", "127.0.0.1"]
    assert ray.cluster_resources()["CPU"] == 2


def test_four_shards_on_two_nodes_give_one_runs_bytes(cluster, tmp_path):
    binpick.synth(tmp_path / "one", count=8, **OPTS)
    s = bray.synth(out=tmp_path / "ray", count=8, shards=4, **OPTS)
    assert (s["shards"], s["frames"]) == (4, 8)
    assert len(s["render_s"]) == 4 and all(t > 0 for t in s["render_s"])
    assert len(set(s["nodes"])) == 2, "both nodes rendered"
    assert _tree(tmp_path / "ray") == _tree(tmp_path / "one")
    # Shards written by the workers into a shared scratch folder: the same bytes.
    bray.synth(out=tmp_path / "shared", count=8, shards=3, shared_scratch=True, **OPTS)
    assert _tree(tmp_path / "shared") == _tree(tmp_path / "one")
    # No scratch folders left beside the outputs.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one", "ray", "shared"]
    with pytest.raises(binpick.InvalidInput, match="exists and is not empty"):
        bray.synth(out=tmp_path / "ray", count=2, shards=2, **OPTS)


def test_sharded_eval_gives_one_runs_totals(cluster, tmp_path):
    d = tmp_path / "d"
    binpick.synth(d, count=4, **OPTS)
    whole = binpick.evaluate(d / "cell.toml", d)
    r = bray.eval(cell=d / "cell.toml", dataset=d, shards=3)
    assert strip_timing(r) == strip_timing(whole)
    part = bray.eval(cell=d / "cell.toml", dataset=d, shards=2, frames=(1, 3))
    assert [f["index"] for f in part["per_frame"]] == [1, 2]
    with pytest.raises(binpick.InvalidInput, match="frames 2..9"):
        bray.eval(cell=d / "cell.toml", dataset=d, frames=(2, 9))


# The tasks below are defined in this test module, which the workers cannot import (their
# working directory is not this folder): send them by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


def _flaky(marker, k):
    """Fails the first time it runs for shard k (a marker file remembers), then succeeds."""
    p = os.path.join(marker, f"ran-{k}")
    if not os.path.exists(p):
        open(p, "w").close()
        raise RuntimeError(f"injected failure of shard {k}")
    return k * 10


def _always_fails(k):
    if k == 1:
        raise ValueError("shard one is broken")
    return k


def test_a_failed_task_is_retried_once_then_reported(cluster, tmp_path):
    jobs = [((2 * k, 2 * k + 2), (str(tmp_path), k)) for k in range(3)]
    assert bray._run(_flaky, jobs, num_cpus=1, memory=None, retries=1) == [0, 10, 20]
    # Without retries the same failure is reported, shard by shard, never dropped.
    for f in tmp_path.iterdir():
        f.unlink()
    with pytest.raises(bray.ShardError) as e:
        bray._run(_flaky, jobs, num_cpus=1, memory=None, retries=0)
    assert [f[0] for f in e.value.failures] == [0, 1, 2]
    jobs = [((k, k + 1), (k,)) for k in range(3)]
    with pytest.raises(bray.ShardError, match=r"shard 1 \(frames 1-1\) failed after 2 attempts: .*shard one is broken"):
        bray._run(_always_fails, jobs, num_cpus=1, memory=None, retries=1)
    # A shard whose settings the library refuses: reported, and no output left behind.
    with pytest.raises(bray.ShardError, match=r"shard 0 \(frames 0-1\) failed .*objects: 999 per frame"):
        bray.synth(out=tmp_path / "bad", count=4, shards=2, **{**OPTS, "objects": 999})
    assert not (tmp_path / "bad").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bad.shards-")]


def test_split_tiles_the_frames():
    assert bray.split(10, 4) == [(0, 3), (3, 6), (6, 8), (8, 10)]
    assert bray.split(3, 8) == [(0, 1), (1, 2), (2, 3)]
    for bad in [(0, 2), (5, 0)]:
        with pytest.raises(binpick.InvalidInput):
            bray.split(*bad)
