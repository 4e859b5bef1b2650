"""Batch runs of ``face-filter analyze`` and ``face-filter annotate`` over a corpus.

A corpus is a list of inputs; each input is an item itself or a folder searched for items:

- ``analyze``: a bag, as :mod:`face_filter.io.bag` reads it: a bare ``.mcap`` file, or a folder
  holding ``metadata.yaml`` or ``.mcap`` files (one bag, its files read together: to batch
  bare ``.mcap`` files of one folder, pass them, ``DIR/*.mcap``);
- ``annotate``: a UPNA-layout dataset root (a folder holding ``User_XX`` folders), a video file
  or a bag (``tools.annotate_video``).

Folders that are not items are searched recursively (sorted, hidden entries and the ``--out``
folder skipped); an item found is not searched further. Each item's outputs, exactly those of the
single-input command, go to ``OUT/NAME`` (the item's name without ``.mcap`` or a video suffix,
made unique with ``-2``, ``-3``… in input order), written into ``OUT/.NAME.partial-…`` and renamed
into place when complete: ``OUT/NAME`` holds a whole result, the previous one, or nothing.

Items run one after the other (``workers = 1``, in this process), in ``workers`` spawned worker
processes (``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method: no ROS or
DDS state is forked), or on a Dask distributed cluster (``scheduler``: a scheduler address, or
``local`` for a ``LocalCluster`` of ``workers`` single-threaded processes on 127.0.0.1). Dask
workers need face_filter installed and the inputs and OUT at the same paths (a shared file
system), and one thread each (``dask worker ADDRESS --nthreads 1``): pyplot is not thread-safe.

A failing item does not stop the others: it is reported in one line, and the batch's exit code is
1. ``OUT/batch.json`` (written atomically at the end) lists per item its input, name, status
(``ok`` or ``failed``), seconds, output folder and error.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

COMMANDS = ("analyze", "annotate")
ENGINES = ("serial", "pool", "dask")
LOCAL_SCHEDULER = "local"
SUMMARY_FILE = "batch.json"
CONNECT_TIMEOUT_S = 10.0  # for a Dask scheduler address
_USER_FOLDER = re.compile(r"User_\d\d")
_ITEM_LOCK = threading.Lock()  # one item at a time per process (pyplot is not thread-safe)


# --- inputs -------------------------------------------------------------------------------------


def is_bag(path: Path) -> bool:
    """A bare ``.mcap`` file, or a folder with ``metadata.yaml`` or ``.mcap`` files in it. A
    folder that cannot be looked into (no permission) counts as one: it becomes an item of its
    own that fails with one line, and the others go on."""
    if path.is_file():
        return path.suffix == ".mcap"
    try:
        return path.is_dir() and (
            (path / "metadata.yaml").is_file() or any(p.is_file() for p in path.glob("*.mcap"))
        )
    except PermissionError:
        return True


def is_dataset(path: Path) -> bool:
    """A folder holding at least one ``User_XX`` folder (a UPNA-layout root)."""
    return path.is_dir() and any(
        p.is_dir() and _USER_FOLDER.fullmatch(p.name) for p in path.iterdir()
    )


def is_annotate_item(path: Path) -> bool:
    """What ``annotate`` takes: a UPNA-layout dataset, a video file or a bag."""
    from face_filter.tools.annotate_input import is_video

    return is_dataset(path) or is_video(path) or is_bag(path)


ACCEPTS: dict[str, Callable[[Path], bool]] = {"analyze": is_bag, "annotate": is_annotate_item}
ITEM_KIND = {
    "analyze": "bag (rosbag2 folder or .mcap file)",
    "annotate": "video, bag or UPNA-layout dataset (a folder with User_XX folders)",
}


def expand_inputs(
    command: str, inputs: Sequence[Path | str], exclude: Path | None = None
) -> list[Path]:
    """The items of ``inputs`` in order (module docstring), each once.

    Parameters
    ----------
    command : ``"analyze"`` or ``"annotate"``.
    inputs : files and folders as the user gave them.
    exclude : a folder never searched (the batch's output folder).

    Returns
    -------
    list of Path
        The items, paths as given (joined below a searched folder).

    Raises
    ------
    ValueError
        An input that does not exist, is neither an item nor a folder, or holds no item.

    Examples
    --------
    >>> expand_inputs("analyze", ["corpus/run_1.mcap", "corpus/day_2"])  # doctest: +SKIP
    [PosixPath('corpus/run_1.mcap'), PosixPath('corpus/day_2/a'), PosixPath('corpus/day_2/b')]
    """
    accepts, kind = ACCEPTS[command], ITEM_KIND[command]
    excluded = exclude.resolve() if exclude is not None else None
    items: list[Path] = []
    seen: set[Path] = set()
    for given in map(Path, inputs):
        if not given.exists():
            raise ValueError(f"no such input: {given}")
        if accepts(given):
            found = [given]
        elif given.is_dir():
            found = list(_search(given, accepts, excluded))
            if not found:
                raise ValueError(f"{given}: no {kind} in this folder or below")
        else:
            raise ValueError(f"{given} is not a {kind} nor a folder of them")
        for path in found:
            if path.resolve() not in seen:
                seen.add(path.resolve())
                items.append(path)
    return items


def _search(folder: Path, accepts: Callable[[Path], bool], exclude: Path | None) -> Iterator[Path]:
    """Items below ``folder`` in sorted order; an item's own contents are not searched."""
    try:
        entries = sorted(folder.iterdir())
    except OSError as err:
        raise ValueError(f"cannot list {folder}: {err.strerror}") from None
    for entry in entries:
        if entry.name.startswith(".") or (exclude is not None and entry.resolve() == exclude):
            continue
        if accepts(entry):
            yield entry
        elif entry.is_dir():
            yield from _search(entry, accepts, exclude)


def item_names(items: Sequence[Path]) -> list[str]:
    """One output folder name per item: the name without a ``.mcap`` or video suffix, made unique
    in order with ``-2``, ``-3``…; never the summary file's name.

    Examples
    --------
    >>> item_names([Path("a/run"), Path("b/run"), Path("c/run.mcap"), Path("take")])
    ['run', 'run-2', 'run-3', 'take']
    """
    from face_filter.tools.annotate_input import VIDEO_SUFFIXES

    used = {SUMMARY_FILE}
    names = []
    for item in items:
        stem = item.suffix == ".mcap" or item.suffix.lower() in VIDEO_SUFFIXES
        base = (item.stem if stem else item.name) or "item"
        name, k = base, 1
        while name in used:
            k += 1
            name = f"{base}-{k}"
        used.add(name)
        names.append(name)
    return names


# --- one item -----------------------------------------------------------------------------------


def _analyze(source: Path, out: Path, options: dict[str, Any]) -> list[str]:
    from face_filter.tools.bag_analysis import analyze_bag

    warnings: list[str] = []
    analyze_bag(source, out, **options, on_warning=warnings.append)
    return warnings


def _annotate(source: Path, out: Path, options: dict[str, Any]) -> list[str]:
    from face_filter.tools.annotate_video import VIDEO_OPTIONS, annotate_item

    if not is_dataset(source):
        summary = annotate_item(source, out, **{k: options[k] for k in VIDEO_OPTIONS})
        return list(summary["notes"])
    from face_filter.data.sequence import open_database
    from face_filter.tools.annotate import annotate_dataset

    dataset_options = {k: v for k, v in options.items() if k not in VIDEO_OPTIONS}
    annotate_dataset(open_database(source), out, **dataset_options)
    return []


RUNNERS: dict[str, Callable[[Path, Path, dict[str, Any]], list[str]]] = {
    "analyze": _analyze,
    "annotate": _annotate,
}


def run_item(command: str, source: str, target: str, options: dict[str, Any]) -> dict[str, Any]:
    """Run ``command`` on one item into ``target`` whole or not at all; never raises.

    The outputs are written to a hidden sibling folder, renamed to ``target`` when complete
    (replacing an earlier ``target``); on failure the partial folder is removed.

    Parameters
    ----------
    command : ``"analyze"`` or ``"annotate"``.
    source : the item's path.
    target : its output folder.
    options : keyword arguments of ``analyze_bag`` or ``annotate_dataset`` after the paths.

    Returns
    -------
    dict
        ``status`` (``ok``/``failed``), ``seconds``, ``warnings`` and on failure ``error``
        (one line).
    """
    start = time.perf_counter()
    target_path = Path(target)
    partial = target_path.with_name(f".{target_path.name}.partial-{uuid.uuid4().hex[:8]}")
    with _ITEM_LOCK:
        try:
            warnings = RUNNERS[command](Path(source), partial, dict(options))
            _move_into_place(partial, target_path)
        except Exception as exc:  # the item fails, the batch goes on
            shutil.rmtree(partial, ignore_errors=True)
            return {
                "status": "failed",
                "seconds": time.perf_counter() - start,
                "warnings": [],
                "error": one_line_error(exc),
            }
    return {"status": "ok", "seconds": time.perf_counter() - start, "warnings": warnings}


def one_line_error(exc: BaseException) -> str:
    """The exception as one line: its message (input errors are ValueError), else type: message."""
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename}: {exc.strerror}" if exc.filename else exc.strerror
    text = " ".join(str(exc).split()) or repr(exc)
    return text if isinstance(exc, ValueError | OSError) else f"{type(exc).__name__}: {text}"


def _move_into_place(partial: Path, target: Path) -> None:
    """Rename the finished ``partial`` folder to ``target``, an existing ``target`` replaced."""
    if not partial.is_dir():
        partial.mkdir(parents=True)
    if target.exists() or target.is_symlink():
        old = target.with_name(f".{target.name}.old-{uuid.uuid4().hex[:8]}")
        target.rename(old)
        partial.rename(target)
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink()
    else:
        partial.rename(target)


# --- engines ------------------------------------------------------------------------------------

_Task = tuple[str, str, str, dict[str, Any]]  # command, source, target, options


def _run_serial(tasks: Sequence[_Task]) -> Iterator[tuple[int, dict[str, Any]]]:
    for index, task in enumerate(tasks):
        yield index, run_item(*task)


def _run_pool(tasks: Sequence[_Task], workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
        futures = {pool.submit(run_item, *task): index for index, task in enumerate(tasks)}
        try:
            for future in as_completed(futures):
                yield futures[future], _future_result(future.result)
        finally:
            for future in futures:
                future.cancel()


def _future_result(result: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """The item's result, or a failure when its worker died (``run_item`` itself never raises)."""
    try:
        return result()
    except Exception as exc:
        return {
            "status": "failed",
            "seconds": None,
            "warnings": [],
            "error": f"worker failed: {one_line_error(exc)}",
        }


def dask_client(scheduler: str, workers: int):
    """A ``distributed.Client`` of ``scheduler`` (``local``: a new LocalCluster of ``workers``
    single-threaded processes on 127.0.0.1, no dashboard); ValueError naming ``--scheduler``
    when dask is missing or the scheduler cannot be reached within ``CONNECT_TIMEOUT_S``.

    The address is probed with one plain connection first: a Client that fails to connect
    leaves a half-made object whose finaliser times out again at exit."""
    try:
        import distributed
    except ImportError:
        raise ValueError(
            "--scheduler needs the dask 'distributed' package (pip install distributed)"
        ) from None
    try:
        if scheduler == LOCAL_SCHEDULER:
            cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            )
            return distributed.Client(cluster, set_as_default=False)
        asyncio.run(_probe(scheduler))
        return distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except Exception as exc:
        raise ValueError(
            f"--scheduler {scheduler}: cannot use this Dask scheduler: {one_line_error(exc)}"
        ) from None


async def _probe(address: str) -> None:
    """Open and close one connection to a Dask address (OSError, ValueError when impossible)."""
    from distributed.comm import connect

    comm = await connect(address, timeout=CONNECT_TIMEOUT_S)
    await comm.close()


def _run_dask(tasks: Sequence[_Task], client, token: str) -> Iterator[tuple[int, dict[str, Any]]]:
    from distributed import as_completed

    futures = [
        client.submit(run_item, *task, key=f"face-filter-{task[0]}-{token}-{index}", pure=False)
        for index, task in enumerate(tasks)
    ]
    index_of = {future.key: index for index, future in enumerate(futures)}
    try:
        for future in as_completed(futures, loop=client.loop):
            yield index_of[future.key], _future_result(future.result)
    finally:
        client.cancel(futures)


# --- progress -----------------------------------------------------------------------------------


class Progress:
    """Items finished: a tqdm bar when stderr is a terminal, else one line per item; a failed
    item always gets its own line."""

    def __init__(self, command: str, total: int, stream=None, bar: bool | None = None) -> None:
        self.command = command
        self.total = total
        self.stream = stream or sys.stderr
        self.done = 0
        use_bar = self.stream.isatty() if bar is None else bar
        self.bar = None
        if use_bar:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=command, unit="item", file=self.stream)

    def finished(self, name: str, source: str, result: dict[str, Any]) -> None:
        self.done += 1
        prefix = f"face-filter {self.command}:"
        lines = [f"{prefix} warning: {name}: {text}" for text in result["warnings"]]
        if result["status"] != "ok":
            lines.append(f"{prefix} error: {source}: {result['error']}")
        elif self.bar is None:
            lines.append(
                f"{prefix} [{self.done}/{self.total}] {name} ok ({result['seconds']:.2f} s)"
            )
        for line in lines:
            if self.bar is not None:
                self.bar.write(line, file=self.stream)
            else:
                print(line, file=self.stream, flush=True)
        if self.bar is not None:
            self.bar.update()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# --- the batch ----------------------------------------------------------------------------------


@dataclass
class BatchResult:
    """What :func:`run_batch` did: the summary written to ``OUT/batch.json``."""

    summary: dict[str, Any]

    @property
    def failed(self) -> int:
        return self.summary["failed"]


def run_batch(
    command: str,
    items: Sequence[Path],
    out_dir: Path,
    options: dict[str, Any],
    workers: int = 1,
    scheduler: str | None = None,
    progress: Progress | None = None,
    engine: str | None = None,
) -> BatchResult:
    """Run ``command`` on every item into ``out_dir/NAME`` and write ``out_dir/batch.json``.

    Parameters
    ----------
    command : ``"analyze"`` or ``"annotate"``.
    items : the items (:func:`expand_inputs`).
    out_dir : the batch's output folder (created).
    options : keyword arguments of ``analyze_bag`` / ``annotate_dataset`` after the paths;
        picklable.
    workers : 1 runs in this process; more, a spawned process pool of that size (or the
        LocalCluster's size with ``scheduler="local"``).
    scheduler : a Dask scheduler address, ``"local"``, or None for no Dask.
    progress : receives each finished item (default: none).
    engine : ``"serial"``, ``"pool"`` or ``"dask"`` to force one (a pool of one worker, for a
        measurement); default: dask with a scheduler, else a pool when ``workers`` > 1 and
        there are several items, else serial.

    Returns
    -------
    BatchResult
        The summary; items in input order, each with ``input``, ``name``, ``status``,
        ``seconds``, ``output`` and ``error`` (failed items).

    Examples
    --------
    >>> items = expand_inputs("analyze", ["corpus"])  # doctest: +SKIP
    >>> run_batch("analyze", items, Path("out"), {}, workers=2).failed  # doctest: +SKIP
    0
    """
    if command not in COMMANDS:
        raise ValueError(f"unknown batch command {command!r}; expected one of {COMMANDS}")
    check_workers(workers)
    client = dask_client(scheduler, workers) if scheduler else None
    out_dir.mkdir(parents=True, exist_ok=True)
    names = item_names(items)
    tasks = [
        (command, str(item), str(out_dir / name), options) for item, name in zip(items, names)
    ]
    entries: list[dict[str, Any]] = [
        {"input": str(item), "name": name, "status": "not run", "seconds": None, "output": None}
        for item, name in zip(items, names)
    ]
    start = time.perf_counter()
    if engine is None:
        engine = "dask" if client else ("pool" if workers > 1 and len(tasks) > 1 else "serial")
    elif engine not in ENGINES or (engine == "dask") != (client is not None):
        raise ValueError(f"engine {engine!r} with scheduler {scheduler!r}: expected {ENGINES}")
    try:
        if engine == "dask":
            results = _run_dask(tasks, client, uuid.uuid4().hex[:8])
        elif engine == "pool":
            results = _run_pool(tasks, workers)
        else:
            results = _run_serial(tasks)
        for index, result in results:
            entry = entries[index]
            entry.update(status=result["status"], seconds=result["seconds"])
            if result["status"] == "ok":
                entry["output"] = tasks[index][2]
            else:
                entry["error"] = result["error"]
            if result["warnings"]:
                entry["warnings"] = result["warnings"]
            if progress is not None:
                progress.finished(entry["name"], entry["input"], result)
    finally:
        if client is not None:
            _close_client(client)
        summary = {
            "command": command,
            "engine": engine,
            "workers": workers,
            "scheduler": scheduler,
            "seconds": time.perf_counter() - start,
            "items_total": len(entries),
            "ok": sum(e["status"] == "ok" for e in entries),
            "failed": sum(e["status"] == "failed" for e in entries),
            "options": options,
            "items": entries,
        }
        write_json_atomically(out_dir / SUMMARY_FILE, summary)
    return BatchResult(summary)


def _close_client(client) -> None:
    cluster = client.cluster
    client.close()
    if cluster is not None and type(cluster).__name__ == "LocalCluster":
        cluster.close()


def check_workers(workers: int) -> None:
    """ValueError naming ``--workers`` unless it is a positive integer."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"--workers must be a whole number >= 1, got {workers!r}")


def write_json_atomically(path: Path, data: Any) -> None:
    """Write ``data`` as JSON to a temporary sibling, fsync, then rename over ``path``."""
    temporary = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with temporary.open("w") as stream:
            stream.write(json.dumps(data, indent=2, default=str) + "\n")
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


# --- the CLI ------------------------------------------------------------------------------------


def analyze_options(args) -> dict[str, Any]:
    """``analyze_bag``'s keyword arguments from the ``analyze`` command line."""
    return {
        "truth": args.truth,
        "measured": args.measured,
        "estimates": args.estimates,
        "landmarks": list(args.landmarks),
        "max_pending": args.max_pending,
        "figures": args.figures,
    }


def annotate_options(args) -> dict[str, Any]:
    """``annotate_dataset``'s and ``annotate_item``'s keyword arguments from the ``annotate``
    command line (each item takes its own)."""
    from face_filter.tools.annotate_video import video_options

    return {
        "users": args.users,
        "videos": args.videos,
        "scenario": args.scenario,
        "seed": args.seed,
        "fps": args.fps,
        **video_options(args),
    }


OPTIONS = {"analyze": analyze_options, "annotate": annotate_options}


def run_batch_command(command: str, inputs: Sequence[Path], args) -> int:
    """``face-filter analyze|annotate INPUT... --out OUT [--workers N] [--scheduler ADDRESS]``:
    0 when every item succeeded, 1 when any failed; input errors raise ValueError."""
    check_workers(args.workers)
    items = expand_inputs(command, inputs, exclude=args.out)
    if command == "annotate":
        from face_filter.tools.annotate_video import check_video_options

        check_video_options(args, items)
    progress = Progress(command, len(items))
    try:
        options = OPTIONS[command](args)
        result = run_batch(
            command, items, args.out, options, args.workers, args.scheduler, progress
        )
    finally:
        progress.close()
    s = result.summary
    where = (
        f"Dask {args.scheduler}" if args.scheduler else f"{s['engine']}, {args.workers} workers"
    )
    print(
        f"{command}: {s['items_total']} items, {s['ok']} ok, {s['failed']} failed "
        f"in {s['seconds']:.1f} s ({where}); wrote {args.out / SUMMARY_FILE}"
    )
    return 1 if s["failed"] else 0
