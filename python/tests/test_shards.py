"""Shards without Ray: `synth(first_frame=)` + `merge_datasets` give one run's bytes (and the
CLI's), `evaluate` over ranges + `merge_reports` give one run's totals, and bad shard sets
raise errors naming the shard."""

import hashlib
import json

import pytest

import binpick
from conftest import FIX, strip_timing

MESH = FIX / "meshes" / "fandisk.obj"
OPTS = dict(meshes=[MESH], mesh_scale=0.02, seed=9, objects=4, width=128, height=96)


def _tree(root):
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def one_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("one") / "d"
    binpick.synth(d, count=5, **OPTS)
    return d


def test_shards_merge_into_one_runs_bytes_and_the_clis(one_run, tmp_path, cli):
    a = binpick.synth(tmp_path / "a", count=2, **OPTS)
    b = binpick.synth(tmp_path / "b", count=3, first_frame=2, **OPTS)
    assert (a["first_frame"], b["first_frame"], b["frames"]) == (0, 2, 3)
    s = binpick.merge_datasets([tmp_path / "b", tmp_path / "a"], tmp_path / "m")
    assert s == {"shards": 2, "frames": 5, "annotations": s["annotations"]}
    assert _tree(tmp_path / "m") == _tree(one_run)
    cli("dataset", "merge", tmp_path / "a", tmp_path / "b", "--out", tmp_path / "c", "--json")
    assert _tree(tmp_path / "c") == _tree(one_run)
    # move=True empties the shards and writes the same bytes.
    binpick.merge_datasets([tmp_path / "a", tmp_path / "b"], tmp_path / "mv", move=True)
    assert _tree(tmp_path / "mv") == _tree(one_run)
    assert not (tmp_path / "a" / "frames" / "000000").exists()


def test_bad_shard_sets_name_the_shard(tmp_path):
    binpick.synth(tmp_path / "a", count=2, **OPTS)
    binpick.synth(tmp_path / "gap", count=1, first_frame=3, **OPTS)
    binpick.synth(tmp_path / "seed", count=1, first_frame=2, **{**OPTS, "seed": 10})
    with pytest.raises(binpick.InvalidInput, match=r"shard .*gap: starts at frame 3, but no shard holds frame 2"):
        binpick.merge_datasets([tmp_path / "a", tmp_path / "gap"], tmp_path / "o")
    with pytest.raises(binpick.InvalidInput, match=r"shard .*seed: was rendered with seed = 10"):
        binpick.merge_datasets([tmp_path / "a", tmp_path / "seed"], tmp_path / "o")
    with pytest.raises(binpick.FileError):
        binpick.merge_datasets([tmp_path / "nothing"], tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_reports_of_ranges_merge_into_one_runs_report(one_run, tmp_path, cli):
    cell = one_run / "cell.toml"
    whole = binpick.evaluate(cell, one_run)
    pipe = binpick.Pipeline.from_cell(cell)
    parts = [pipe.evaluate(one_run, frames=(3, 5)), binpick.evaluate(cell, one_run, frames=(0, 3))]
    assert [len(p["per_frame"]) for p in parts] == [2, 3]
    merged = binpick.merge_reports(one_run, parts)
    assert strip_timing(merged) == strip_timing(whole)
    assert merged["stages_ms"].keys() == whole["stages_ms"].keys()
    # The CLI's report files merge the same, and the CLI agrees.
    cli("eval", "--cell", cell, "--dataset", one_run, "--frames", "0..2", "--report", tmp_path / "r0", "--json")
    cli("eval", "--cell", cell, "--dataset", one_run, "--frames", "2..5", "--report", tmp_path / "r1", "--json")
    from_files = binpick.merge_reports(one_run, [tmp_path / "r1" / "report.json", tmp_path / "r0" / "report.json"])
    for k in ("frames", "picked", "pose_success", "pick_success", "precision", "recall", "mask_ap"):
        assert from_files[k] == whole[k], k
    cli_all = cli("eval", "--cell", cell, "--dataset", one_run, "--json")
    assert cli_all["mask_ap"] == whole["mask_ap"] and cli_all["picked"] == whole["picked"]
    with pytest.raises(binpick.InvalidInput, match=r"report second: starts at frame 0, inside report first"):
        binpick.merge_reports(one_run, [parts[1], parts[1]], names=["first", "second"])
    with pytest.raises(binpick.InvalidInput, match="frames 4-6 asked for"):
        pipe.evaluate(one_run, frames=(4, 7))
    with pytest.raises(binpick.InvalidInput, match="not a binpick evaluation report"):
        binpick.merge_reports(one_run, [{"frames": 1}])
    json.dumps(merged)  # plain JSON types all the way down
