"""Safety-validation campaigns: a seeded encounter set split into chunks, each chunk's paired
fast-time simulations run on a Dask cluster (a ``LocalCluster`` on every core by default, or any
scheduler address), reduced into the evaluation metrics (:mod:`companion.sim.eval.metrics`).

Guarantees and how they are kept:

- **Deterministic.** Encounter ``i`` is generated from ``(seed, variant, i)`` alone
  (:func:`companion.sim.eval.encounters.sample_encounter`), never from a worker's state; chunks are
  reduced in index order whatever order they finished in, so the metrics are bit-identical for
  any number of workers or chunk size.
- **Fault tolerant.** Tasks lost with a dead worker are recomputed by the scheduler (``retries``
  on top of Dask's own rescheduling); a chunk is pure, so a recomputed chunk is the same chunk.
- **Resumable.** Every finished chunk is written to ``DIR/chunks/`` atomically (temp file +
  rename) with the campaign's identity; a restarted campaign loads the chunks it has and runs only
  the rest. A chunk file from a different campaign (other seed, variant, strategies, size) is an
  error, never silently mixed in.
- **Worst encounters** (smallest true separation with the equipped strategy) are written as
  scenario YAML files, replayable with ``companion simulate`` and ``sim-vehicle``.

The chunk runner (:func:`run_chunk`) is a plain function of its arguments; the same chunks can be
run in a plain loop (``executor="loop"``) to measure the engine's overhead. The unequipped runs
are computed in closed form by default (``CampaignSpec.unequipped``, see
:mod:`companion.sim.eval.unequipped`); the equipped ones always fly the fast-time loop.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from companion.atomic_file import write_atomic
from companion.config import CompanionConfig, ConfigError, config_from_dict, config_to_dict

#: Per-encounter outcome fields kept for every strategy (what the metrics need).
FIELDS: dict[str, Any] = {
    "nmac": np.bool_,
    "los": np.bool_,
    "completed": np.bool_,
    "manoeuvres": np.int32,
    "flicker": np.int32,
    "reversals": np.int32,
    "uploads": np.int32,
    "restores": np.int32,
    "path_length_m": np.float64,
    "max_dev_m": np.float64,
    "min_distance_m": np.float64,
}
#: 2: ``uploads`` and ``restores`` per run (and the alert-volume trigger: version 1 chunks are
#: refused as another campaign's rather than mixed with this planner's results).
FORMAT_VERSION = 2


class CampaignError(RuntimeError):
    """A campaign cannot run or resume as asked; the message says why."""


@dataclass(frozen=True, kw_only=True)
class CampaignSpec:
    """What a campaign is: the identity stored in every chunk file."""

    encounters: int
    seed: int = 1
    variant: str = "straight"
    strategies: tuple[str, ...] = ("none", "optimal")
    chunk_size: int = 250
    # How the unequipped runs are made (companion.sim.eval.runner): part of the identity, so a
    # campaign never mixes chunks made both ways.
    unequipped: str = "closed-form"
    # The companion configuration every encounter is flown with, as plain values
    # (companion.config.config_to_dict of the whole tree, e.g. from `companion --config FILE
    # campaign`); None: the built-in defaults. Part of the identity, so a campaign never mixes
    # chunks flown with different settings.
    config: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        from companion.sim.eval.runner import UNEQUIPPED_ENGINES

        if self.unequipped not in UNEQUIPPED_ENGINES:
            raise CampaignError(f"--unequipped must be one of {', '.join(UNEQUIPPED_ENGINES)}, got {self.unequipped!r}")
        if self.encounters < 1:
            raise CampaignError(f"--encounters must be >= 1, got {self.encounters}")
        if self.chunk_size < 1:
            raise CampaignError(f"--chunk-size must be >= 1, got {self.chunk_size}")
        if "none" not in self.strategies:
            raise CampaignError("the strategies must include 'none' (the unequipped baseline)")
        if self.config is not None:
            try:
                self.companion_config()
            except ConfigError as exc:
                raise CampaignError(f"campaign config: {exc}") from None

    def companion_config(self) -> CompanionConfig:
        """The configuration the encounters are flown with (see ``config``)."""
        return CompanionConfig() if self.config is None else config_from_dict(self.config, source="campaign config")

    def identity(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["strategies"] = list(self.strategies)
        if self.config is None:
            del d["config"]  # the defaults: the identity campaigns had before the key existed
        d["format_version"] = FORMAT_VERSION
        return d

    def chunks(self) -> list[tuple[int, int]]:
        """``[start, stop)`` index ranges covering ``0 .. encounters - 1``."""
        return [(a, min(a + self.chunk_size, self.encounters)) for a in range(0, self.encounters, self.chunk_size)]


ChunkResult = dict[str, dict[str, np.ndarray]]  # strategy -> field -> (stop - start,) array


def run_chunk(spec: CampaignSpec, start: int, stop: int) -> ChunkResult:
    """Fly encounters ``start .. stop - 1`` with every strategy; pure in its arguments."""
    from companion.sim.eval.runner import run_encounter

    cols: dict[str, dict[str, list[Any]]] = {s: {f: [] for f in FIELDS} for s in spec.strategies}
    cfg = spec.companion_config()
    for i in range(start, stop):
        rec = run_encounter(i, seed=spec.seed, variant=spec.variant, strategies=spec.strategies, cfg=cfg,
                            unequipped=spec.unequipped)  # type: ignore[arg-type]
        for s in spec.strategies:
            run = rec["runs"][s]
            for f in FIELDS:
                cols[s][f].append(run[f])
    return {s: {f: np.asarray(v, dtype=FIELDS[f]) for f, v in c.items()} for s, c in cols.items()}


# --------------------------------------------------------------------------------------------
# Checkpoints


def _chunk_path(out: Path, start: int, stop: int) -> Path:
    return out / "chunks" / f"chunk-{start:09d}-{stop:09d}.npz"


def save_chunk(out: Path, spec: CampaignSpec, start: int, stop: int, result: ChunkResult) -> Path:
    """Write a chunk atomically; a kill mid-write leaves no partial file under the final name."""
    path = _chunk_path(out, start, stop)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"{s}/{f}": a for s, fields in result.items() for f, a in fields.items()}
    buf = io.BytesIO()
    np.savez(buf, __meta__=np.array(json.dumps({"spec": spec.identity(), "start": start, "stop": stop})), **arrays)
    write_atomic(path, buf.getvalue())
    return path


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    """``{"a.b": leaf}`` for nested mappings (other values are leaves)."""
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def identity_difference(here: dict[str, Any], there: Any, limit: int = 3) -> str:  # noqa: ANN401
    """What differs between two campaign identities, for an error message: up to ``limit``
    keys as ``key: <here> here, <there> in the checkpoint`` (a missing ``config`` is the
    built-in defaults)."""
    if not isinstance(there, dict):
        return f"no campaign identity in the checkpoint: {there!r}"
    defaults = config_to_dict(CompanionConfig())
    a = _flat({**here, "config": here.get("config", defaults)})
    b = _flat({**there, "config": there.get("config", defaults)})
    diff = [k for k in sorted(a.keys() | b.keys()) if a.get(k, "(absent)") != b.get(k, "(absent)")]
    parts = [f"{k}: {a.get(k, '(absent)')!r} here, {b.get(k, '(absent)')!r} in the checkpoint" for k in diff[:limit]]
    if len(diff) > limit:
        parts.append(f"and {len(diff) - limit} more")
    return "; ".join(parts) if parts else "another chunk range"


def load_chunk(path: Path, spec: CampaignSpec, start: int, stop: int) -> ChunkResult:
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            arrays = {k: z[k] for k in z.files if k != "__meta__"}
    except (OSError, ValueError, KeyError) as exc:
        raise CampaignError(f"{path}: unreadable checkpoint ({exc}); delete it to recompute that chunk") from None
    if meta.get("spec") != spec.identity() or (meta.get("start"), meta.get("stop")) != (start, stop):
        raise CampaignError(f"{path}: checkpoint of a different campaign ({identity_difference(spec.identity(), meta.get('spec'))}); "
                            "use another --out")
    out: ChunkResult = {s: {} for s in spec.strategies}
    for key, a in arrays.items():
        s, f = key.split("/", 1)
        out.setdefault(s, {})[f] = a
    for s in spec.strategies:
        missing = [f for f in FIELDS if f not in out.get(s, {}) or len(out[s][f]) != stop - start]
        if missing:
            raise CampaignError(f"{path}: checkpoint lacks {s}/{missing[0]}; delete it to recompute that chunk")
    return out


def existing_chunks(out: Path, spec: CampaignSpec) -> dict[tuple[int, int], ChunkResult]:
    have: dict[tuple[int, int], ChunkResult] = {}
    for a, b in spec.chunks():
        p = _chunk_path(out, a, b)
        if p.exists():
            have[(a, b)] = load_chunk(p, spec, a, b)
    return have


# --------------------------------------------------------------------------------------------
# Executors


class Progress:
    """Encounters done, rate and ETA on stderr (one line, rewritten on a terminal)."""

    def __init__(self, total: int, done: int, *, stream: Any = None, min_interval_s: float = 1.0) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.t0 = time.monotonic()
        self.stream = stream if stream is not None else sys.stderr
        self.last = -math.inf
        self.min_interval_s = min_interval_s

    def add(self, n: int, *, force: bool = False) -> None:
        self.done += n
        now = time.monotonic()
        if not force and now - self.last < self.min_interval_s and self.done < self.total:
            return
        self.last = now
        rate = (self.done - self.start_done) / max(now - self.t0, 1e-9)
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        eta_s = "?" if not math.isfinite(eta) else f"{eta:.0f} s"
        tty = getattr(self.stream, "isatty", lambda: False)()
        line = f"campaign: {self.done}/{self.total} encounters ({100 * self.done / self.total:.1f}%), {rate:.1f}/s, ETA {eta_s}"
        self.stream.write(("\r" + line) if tty else line + "\n")
        if tty and self.done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def _loop_results(spec: CampaignSpec, todo: Sequence[tuple[int, int]]) -> Iterator[tuple[tuple[int, int], ChunkResult]]:
    for a, b in todo:
        yield (a, b), run_chunk(spec, a, b)


def start_local_cluster(workers: int) -> Any:  # noqa: ANN401 - distributed.LocalCluster (optional import)
    """The local Dask cluster a campaign runs on without a scheduler address: ``workers``
    single-threaded worker processes on the loopback interface, no dashboard."""
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                        host="127.0.0.1", silence_logs=40)


def _dask_results(spec: CampaignSpec, todo: Sequence[tuple[int, int]], *, scheduler: str | None, workers: int | None,
                  on_client: Callable[[Any], None] | None) -> Iterator[tuple[tuple[int, int], ChunkResult]]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise CampaignError("Dask is not installed: pip install 'daa-companion[campaign]' (or use --executor loop)") from None
    cluster = None
    if scheduler:
        client = Client(scheduler, timeout="30s")
    else:
        cluster = start_local_cluster(workers or os.cpu_count() or 1)
        client = Client(cluster)
    try:
        if on_client is not None:
            on_client(client)
        futures = {client.submit(run_chunk, spec, a, b, key=f"chunk-{spec.seed}-{a}-{b}", pure=False, retries=5): (a, b)
                   for a, b in todo}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# --------------------------------------------------------------------------------------------
# The campaign


@dataclass(frozen=True, kw_only=True)
class CampaignResult:
    spec: CampaignSpec
    metrics: dict[str, dict[str, Any]]  # equipped strategy -> encounter metrics
    worst: list[dict[str, Any]]  # smallest separations with the equipped strategy
    wall_s: float
    computed_chunks: int
    resumed_chunks: int


def reduce_chunks(spec: CampaignSpec, chunks: dict[tuple[int, int], ChunkResult]) -> dict[str, dict[str, np.ndarray]]:
    """Concatenate chunk columns in encounter order: strategy -> field -> (encounters,)."""
    order = spec.chunks()
    missing = [c for c in order if c not in chunks]
    if missing:
        raise CampaignError(f"{len(missing)} chunks missing, first {missing[0]}")
    return {s: {f: np.concatenate([chunks[c][s][f] for c in order]) for f in FIELDS} for s in spec.strategies}


class ColumnRecords(Sequence[dict[str, Any]]):
    """The columns viewed as the per-encounter records :func:`companion.sim.eval.metrics.encounter_metrics`
    reads (``record["runs"][strategy][field]``), without materialising a dict per encounter."""

    class _Runs:
        __slots__ = ("cols", "i")

        def __init__(self, cols: dict[str, dict[str, np.ndarray]], i: int) -> None:
            self.cols, self.i = cols, i

        def __getitem__(self, strategy: str) -> dict[str, Any]:
            c = self.cols[strategy]
            return {f: c[f][self.i].item() for f in c}

    def __init__(self, cols: dict[str, dict[str, np.ndarray]]) -> None:
        self.cols = cols
        self.n = len(next(iter(next(iter(cols.values())).values())))

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: Any) -> Any:  # noqa: ANN401 - Sequence protocol
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(self.n))]
        if not -self.n <= i < self.n:
            raise IndexError(i)
        return {"runs": ColumnRecords._Runs(self.cols, i % self.n)}


def campaign_metrics(spec: CampaignSpec, cols: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, Any]]:
    from companion.sim.eval.metrics import encounter_metrics

    records = ColumnRecords(cols)
    return {s: encounter_metrics(records, s) for s in spec.strategies if s != "none"}


def worst_encounters(spec: CampaignSpec, cols: dict[str, dict[str, np.ndarray]], k: int) -> list[dict[str, Any]]:
    equipped = "optimal" if "optimal" in spec.strategies else next(s for s in spec.strategies if s != "none")
    d = cols[equipped]["min_distance_m"]
    idx = np.argsort(d, kind="stable")[:k]
    return [{"index": int(i), "strategy": equipped, "min_distance_m": float(d[i]),
             "unequipped_min_distance_m": float(cols["none"]["min_distance_m"][i]),
             "nmac": bool(cols[equipped]["nmac"][i]), "los": bool(cols[equipped]["los"][i])} for i in idx]


def scenario_to_dict(scenario: Any) -> dict[str, Any]:
    """A scenario as the plain mapping a scenario file holds (round-trips through
    ``sim_vehicle.scenario.scenario_from_dict``)."""

    def plain(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items() if x is not None}
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, (np.floating, np.integer)):
            return v.item()
        return v

    return plain(dataclasses.asdict(scenario))


def write_worst_scenarios(out: Path, spec: CampaignSpec, worst: list[dict[str, Any]]) -> list[Path]:
    import yaml

    from companion.sim.eval.encounters import encounter_scenario, sample_encounter

    folder = out / "worst"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for rank, w in enumerate(worst, start=1):
        data = scenario_to_dict(encounter_scenario(sample_encounter(w["index"], spec.seed, spec.variant)))
        path = folder / f"worst-{rank:02d}-enc{w['index']}.yaml"
        header = (f"# Campaign seed {spec.seed}, variant {spec.variant}, encounter {w['index']}: "
                  f"{w['strategy']} min separation {w['min_distance_m']:.1f} m "
                  f"(unequipped {w['unequipped_min_distance_m']:.1f} m).\n"
                  f"# Replay: companion simulate --scenario {path.name}   or   sim-vehicle --scenario {path.name}\n")
        write_atomic(path, header + yaml.safe_dump(data, sort_keys=False))
        paths.append(path)
    return paths


def run_campaign(spec: CampaignSpec, out: str | Path, *, executor: str = "dask", scheduler: str | None = None,
                 workers: int | None = None, worst_k: int = 10, progress: bool = True,
                 on_client: Callable[[Any], None] | None = None) -> CampaignResult:
    """Run (or resume) ``spec`` with its checkpoints in ``out``; see the module docstring."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    chunks = existing_chunks(out, spec)
    resumed = len(chunks)
    todo = [c for c in spec.chunks() if c not in chunks]
    prog = Progress(spec.encounters, sum(b - a for a, b in chunks), stream=None if progress else io.StringIO())
    if resumed:
        prog.stream.write(f"campaign: resuming: {resumed} chunks ({prog.done} encounters) already in {out}\n")
    if executor == "loop":
        results = _loop_results(spec, todo)
    elif executor == "dask":
        results = _dask_results(spec, todo, scheduler=scheduler, workers=workers, on_client=on_client)
    else:
        raise CampaignError(f"executor must be 'dask' or 'loop', got {executor!r}")
    for key, res in results:
        save_chunk(out, spec, key[0], key[1], res)
        chunks[key] = res
        prog.add(key[1] - key[0])
    cols = reduce_chunks(spec, chunks)
    metrics = campaign_metrics(spec, cols)
    worst = worst_encounters(spec, cols, worst_k)
    write_worst_scenarios(out, spec, worst)
    result = CampaignResult(spec=spec, metrics=metrics, worst=worst, wall_s=time.monotonic() - t0,
                            computed_chunks=len(todo), resumed_chunks=resumed)
    doc = {"spec": spec.identity(), "metrics": metrics, "worst": worst, "wall_s": round(result.wall_s, 3),
           "computed_chunks": len(todo), "resumed_chunks": resumed}
    write_atomic(out / "metrics.json", json.dumps(doc, indent=1, default=str))
    return result
