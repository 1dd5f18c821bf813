"""Data sets bigger than one machine: sharded rendering and evaluation on `Ray <https://ray.io>`_.

The work is split by frame range, one Ray task per shard, and joined exactly as one run
would have written it. Nothing here schedules: Ray places the tasks, on one machine
(``ray.init()``) or on a running cluster (``ray.init(address=...)``, ``RAY_ADDRESS``, or a
KubeRay ``RayCluster``).

- :func:`synth` renders shards with :func:`binpick.synth` (``first_frame=``) on the workers,
  brings each shard back through Ray's object store (no shared file system needed), and
  merges them into ``out`` with :func:`binpick.merge_datasets`: the same bytes as
  ``binpick synth --count N``.
- :func:`eval` evaluates frame ranges with :meth:`binpick.Pipeline.evaluate` on the workers
  and merges the reports with :func:`binpick.merge_reports`: the same totals as one
  ``binpick eval``. The cell and the data set must be readable at the same path on every node
  (a shared volume, or the local disk with ``ray.init()``).

A task that fails (an exception, or its worker dies) is retried once (``retries=1``); a shard
that still fails raises :class:`ShardError` naming it, after the other shards have finished.
Each task asks Ray for ``num_cpus`` CPUs (default 1) and runs the library on that many threads.

>>> import binpick.ray                                            # doctest: +SKIP
>>> binpick.ray.synth(meshes=["part.stl"], mesh_scale=0.001, count=10000, shards=64,
...                   out="bins", objects=12, seed=7)             # doctest: +SKIP
"""

from __future__ import annotations

import io
import os
import shutil
import tarfile
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

from .errors import Error, InvalidInput

PathLike = Union[str, "os.PathLike[str]"]

__all__ = ["ShardError", "eval", "split", "synth"]


class ShardError(Error):
    """One or more shards failed after their retries.

    ``failures`` lists ``(shard, (start, stop), message)`` for each, ``shard`` counting from
    0 and frames ``start..stop-1``.
    """

    def __init__(self, failures: List[Tuple[int, Tuple[int, int], str]], attempts: int):
        self.failures = failures
        parts = [
            f"shard {k} (frames {a}-{b - 1}) failed after {attempts} attempt"
            f"{'s' if attempts != 1 else ''}: {msg}"
            for k, (a, b), msg in failures
        ]
        super().__init__("; ".join(parts))


def split(count: int, shards: int) -> List[Tuple[int, int]]:
    """``count`` frames in ``shards`` contiguous ranges ``(start, stop)`` of sizes differing by
    at most one, the larger first."""
    if count < 1:
        raise InvalidInput(f"count {count}: at least one frame")
    if shards < 1:
        raise InvalidInput(f"shards {shards}: at least one")
    shards = min(shards, count)
    q, r = divmod(count, shards)
    out, start = [], 0
    for k in range(shards):
        n = q + (1 if k < r else 0)
        out.append((start, start + n))
        start += n
    return out


def _ray():
    try:
        import ray
    except ImportError as e:  # pragma: no cover - the message is the point
        raise ImportError(
            "binpick.ray needs Ray: pip install 'ray[default]' (the same version on every node)"
        ) from e
    return ray


def _connect(address: Optional[str]):
    ray = _ray()
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    return ray


def _default_shards(ray, count: int) -> int:
    cpus = int(ray.cluster_resources().get("CPU", 1))
    return max(1, min(count, cpus))


def _threads(num_cpus: float) -> None:
    """Runs the library on the CPUs Ray gave the task (rayon reads this once per worker)."""
    n = str(max(1, int(num_cpus)))
    os.environ.setdefault("RAYON_NUM_THREADS", n)
    os.environ.setdefault("OMP_NUM_THREADS", n)


def _run(
    fn: Callable[..., Any],
    jobs: Sequence[Tuple[Tuple[int, int], tuple]],
    *,
    num_cpus: float,
    memory: Optional[int],
    retries: int,
    on_done: Optional[Callable[[int, Any], None]] = None,
) -> List[Any]:
    """Runs ``fn(*args)`` as one Ray task per job (``(frames, args)``), each retried up to
    ``retries`` times on an exception or a lost worker; returns the results in job order, or
    raises :class:`ShardError` naming every job that still failed. ``on_done(k, result)`` is
    called as each job finishes (in completion order)."""
    ray = _ray()
    if retries < 0:
        raise InvalidInput(f"retries {retries}: 0 or more")
    opts: Dict[str, Any] = {
        "num_cpus": num_cpus,
        "max_retries": retries,
        "retry_exceptions": True,
    }
    if memory is not None:
        opts["memory"] = memory
    remote = ray.remote(fn).options(**opts)
    refs = [remote.remote(*args) for _, args in jobs]
    index = {r.hex(): k for k, r in enumerate(refs)}
    results: List[Any] = [None] * len(refs)
    failures = []
    pending = list(refs)
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        for ref in done:
            k = index[ref.hex()]
            try:
                results[k] = ray.get(ref)
            except Exception as e:  # RayTaskError, WorkerCrashedError, ...
                cause = getattr(e, "cause", None) or e
                msg = " ".join(str(cause).split()) or type(cause).__name__
                failures.append((k, jobs[k][0], msg))
                continue
            if on_done is not None:
                on_done(k, results[k])
    if failures:
        failures.sort()
        raise ShardError(failures, retries + 1)
    return results


def _node_id() -> str:
    """The Ray node this task runs on."""
    return _ray().get_runtime_context().get_node_id()


def _synth_shard(
    first: int, count: int, meshes: List[Tuple[str, bytes]], opts: dict, shared: Optional[str]
) -> dict:
    """On a worker: renders frames first..first+count-1 into `shared` (a folder all nodes
    see) or into a scratch folder whose files come back as a tar archive; and the times."""
    import binpick

    _threads(opts.pop("_num_cpus", 1))
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="binpick-shard-") as tmp:
        paths = []
        for name, data in meshes:
            p = Path(tmp, "meshes", name)
            p.parent.mkdir(exist_ok=True)
            p.write_bytes(data)
            paths.append(str(p))
        out = Path(shared) if shared else Path(tmp, "shard")
        if out.exists():  # a retried task starts again from nothing
            shutil.rmtree(out)
        summary = binpick.synth(out, meshes=paths, count=count, first_frame=first, **opts)
        render_s = time.perf_counter() - t0
        data = None
        if not shared:
            buf = io.BytesIO()
            with tarfile.open(fileobj=buf, mode="w") as tar:
                tar.add(out, arcname=".")
            data = buf.getvalue()
    summary.pop("out", None)
    return {
        "tar": data,
        "summary": summary,
        "render_s": render_s,
        "task_s": time.perf_counter() - t0,
        "node": _node_id(),
    }


def synth(
    *,
    out: PathLike,
    count: int,
    shards: Optional[int] = None,
    meshes: Sequence[PathLike] = (),
    seed: int = 1,
    objects: int = 8,
    width: int = 640,
    height: int = 480,
    mesh_scale: float = 1.0,
    mesh_unit: Optional[str] = None,
    preset: Optional[str] = None,
    spoofs: Optional[int] = None,
    backdrop: str = "standard",
    no_noise: bool = False,
    num_cpus: float = 1,
    memory: Optional[int] = None,
    retries: int = 1,
    address: Optional[str] = None,
    shared_scratch: bool = False,
) -> Dict[str, Any]:
    """Renders ``count`` frames as ``shards`` Ray tasks (default: one per CPU of the cluster,
    at most one per frame) and merges them into ``out``: byte for byte what ``binpick synth
    --count COUNT --out OUT`` (or :func:`binpick.synth`) writes with the same options.

    The options are :func:`binpick.synth`'s (``mesh_unit="mm"`` is ``mesh_scale=0.001``). The
    mesh files are read here and sent to the workers, so they need not exist on the nodes.
    ``num_cpus`` and ``memory`` (bytes) are what each task asks Ray for; ``address`` is passed
    to ``ray.init`` when Ray is not initialized yet. ``out`` must not exist or be empty.

    Shards travel back through Ray's object store (about 7 MB a 640 x 480 frame) and are
    written out here. With ``shared_scratch=True`` the workers write their shards straight
    into a scratch folder beside ``out`` instead, which must then be on a volume every node
    mounts at the same path (NFS, a KubeRay PVC): nothing but summaries crosses the network
    to this process, which only merges (renames).

    Returns the merge's summary (``shards``, ``frames``, ``annotations``) with ``out``,
    ``elapsed_s`` (the whole call), ``render_s`` and ``task_s`` (per shard, on its worker),
    ``unpack_s`` and ``merge_s`` (here, writing the shards out and merging them),
    and ``nodes`` (the Ray node id of each shard's worker).
    """
    t0 = time.perf_counter()
    if mesh_unit is not None:
        scales = {"m": 1.0, "mm": 0.001}
        if mesh_unit not in scales:
            raise InvalidInput(f"mesh_unit {mesh_unit!r}: use 'm' or 'mm'")
        mesh_scale = scales[mesh_unit]
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise InvalidInput(f"out: {out} exists and is not empty")
    mesh_files = []
    names = set()
    for m in meshes:
        p = Path(m)
        if p.name in names:
            raise InvalidInput(f"meshes: two files named {p.name} (the file stem names the category)")
        names.add(p.name)
        try:
            mesh_files.append((p.name, p.read_bytes()))
        except OSError as e:
            from .errors import FileError

            raise FileError(e.errno, f"{p}: {e.strerror}") from e
    ray = _connect(address)
    ranges = split(count, shards if shards is not None else _default_shards(ray, count))
    opts = dict(
        seed=seed,
        objects=objects,
        width=width,
        height=height,
        mesh_scale=mesh_scale,
        preset=preset,
        spoofs=spoofs,
        backdrop=backdrop,
        no_noise=no_noise,
        _num_cpus=num_cpus,
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}.shards-", dir=out.parent))
    dirs = [scratch / f"{k:05d}" for k in range(len(ranges))]
    info: Dict[int, dict] = {}

    unpack_s = [0.0]

    def unpack(k: int, r: dict) -> None:
        t = time.perf_counter()
        data = r.pop("tar")
        info[k] = r
        if data is None:  # written by the worker into the shared scratch folder
            return
        with tarfile.open(fileobj=io.BytesIO(data), mode="r") as tar:
            if hasattr(tarfile, "data_filter"):  # Python 3.12, and 3.9-3.11 since 2023
                tar.extractall(dirs[k], filter="data")
            else:  # pragma: no cover
                tar.extractall(dirs[k])
        unpack_s[0] += time.perf_counter() - t

    try:
        meshes_ref = ray.put(mesh_files)
        jobs = [
            ((a, b), (a, b - a, meshes_ref, dict(opts), str(d.resolve()) if shared_scratch else None))
            for (a, b), d in zip(ranges, dirs)
        ]
        _run(
            _synth_shard,
            jobs,
            num_cpus=num_cpus,
            memory=memory,
            retries=retries,
            on_done=unpack,
        )
        from . import merge_datasets

        t_merge = time.perf_counter()
        summary = merge_datasets([str(d) for d in dirs], out, move=True)
        merge_s = time.perf_counter() - t_merge
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    summary.update(
        out=str(out),
        elapsed_s=time.perf_counter() - t0,
        render_s=[info[k]["render_s"] for k in range(len(ranges))],
        task_s=[info[k]["task_s"] for k in range(len(ranges))],
        nodes=[info[k]["node"] for k in range(len(ranges))],
        unpack_s=unpack_s[0],
        merge_s=merge_s,
    )
    return summary


def _eval_shard(cell: str, dataset: str, frames: Tuple[int, int], num_cpus: float) -> dict:
    """On a worker: the evaluation report of one frame range."""
    import binpick

    _threads(num_cpus)
    return binpick.Pipeline.from_cell(cell).evaluate(dataset, frames=frames)


def eval(
    *,
    cell: PathLike,
    dataset: PathLike,
    shards: Optional[int] = None,
    frames: Optional[Tuple[int, int]] = None,
    num_cpus: float = 1,
    memory: Optional[int] = None,
    retries: int = 1,
    address: Optional[str] = None,
) -> Dict[str, Any]:
    """Evaluates the whole pick over ``dataset`` (all its frames, or ``frames=(start, stop)``)
    as ``shards`` Ray tasks and merges their reports: the report one ``binpick eval --cell CELL
    --dataset DATASET`` gives (the same counts, rates and APs; timings over all frames), as a
    dict with ``per_frame``. Each task builds the pipeline from ``cell`` on its worker, so the
    cell, its models and the data set must be at these paths on every node.
    """
    import json

    dataset = Path(dataset).resolve()
    cell = Path(cell).resolve()
    try:
        n = len(json.loads((dataset / "coco.json").read_text())["images"])
    except (OSError, ValueError, KeyError) as e:
        raise InvalidInput(f"dataset {dataset}: cannot read its coco.json images ({e})") from e
    lo, hi = frames if frames is not None else (0, n)
    if not (0 <= lo < hi <= n):
        raise InvalidInput(f"frames {lo}..{hi}: the data set has frames 0..{n}")
    ray = _connect(address)
    ranges = [
        (lo + a, lo + b)
        for a, b in split(hi - lo, shards if shards is not None else _default_shards(ray, hi - lo))
    ]
    jobs = [(r, (str(cell), str(dataset), r, num_cpus)) for r in ranges]
    reports = _run(_eval_shard, jobs, num_cpus=num_cpus, memory=memory, retries=retries)
    from . import merge_reports

    names = [f"shard {k} (frames {a}-{b - 1})" for k, (a, b) in enumerate(ranges)]
    return merge_reports(dataset, reports, names=names)
