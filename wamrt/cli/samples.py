"""``wamrt samples list|show|export``: the trajectory store, read from disk (no daemon needed)."""

from __future__ import annotations

import argparse
import csv
import io
import json
import time
from pathlib import Path

import msgspec

from wamrt.errors import WamrtError
from wamrt.files import atomic_write_bytes
from wamrt.trajectories.store import TrajectoryStore, record_problems


def _store(args: argparse.Namespace) -> TrajectoryStore:
    from wamrt.cli.common import load as _config

    if args.store and not Path(args.store).is_dir():  # a typo is not an empty store
        why = "not a directory" if Path(args.store).exists() else "no such directory"
        raise WamrtError(f"--store {args.store!r}: {why}")
    store = TrajectoryStore(args.store) if args.store else TrajectoryStore.for_config(_config(args.config))
    if store.dir.exists() and not store.dir.is_dir():
        raise WamrtError(f"{store.dir}: not a directory (a trajectory store is a directory of JSON files)")
    return store


def cmd_list(args: argparse.Namespace) -> int:
    store = _store(args)
    rows = store.summaries(args.kind)
    if args.json:
        print(msgspec.json.encode(rows).decode())
        return 0
    print(f"{'id':<36} {'kind':<8} {'source':<10} {'task':<6} {'created (UTC)':<20} {'reward':>8} {'B':>3}")
    bad_times = []
    for r in rows:
        try:
            created = time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(r.created))
        except (OverflowError, OSError, ValueError):  # one bad record is reported, the rest listed
            created = "(not a time)"
            bad_times.append(r)
        reward = "" if r.reward is None else f"{r.reward:.3f}"
        knocked = "" if r.knocked is None else str(r.knocked)
        print(f"{r.id:<36} {r.kind:<8} {r.source:<10} {r.task:<6} {created:<20} {reward:>8} {knocked:>3}")
    for r in bad_times:
        print(f"({r.id}: created {r.created!r} is not a time)")
    for name in store.skipped:
        print(f"(skipped {name}: {store.skip_reasons.get(name, 'not a trajectory record')})")
    print(f"{len(rows)} trajectories in {store.dir}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    rec = _store(args).load(args.id)
    if args.plot:
        from wamrt.rig.plots import record_view
        from wamrt.task import task as task_by_name

        try:
            task = task_by_name(rec.task)
        except KeyError:
            raise WamrtError(f"{rec.id}: unknown task {rec.task!r}, no scene to draw it in") from None
        print(f"wrote {record_view(rec, Path(args.plot), task)}")
    if args.json:
        print(msgspec.json.format(msgspec.json.encode(rec), indent=2).decode())
        return 0
    print(f"{rec.id}: {rec.kind} from {rec.source}, task {rec.task}, method {rec.method or '-'}")
    print(f"  reward {rec.reward}, path length {rec.path_length}, knocked {rec.knocked}, parents {rec.parents}")
    for name, a in rec.arms.items():
        print(f"  {name}: {len(a.points)} points, original {len(a.original)}, I_cut {a.cut}, I_con {a.connect}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    store = _store(args)
    records = [store.load(i) for i in args.ids] if args.ids else list(store.records(args.kind))
    if not records:
        raise WamrtError(f"nothing to export from {store.dir}")
    bad = [f"{r.id}: {'; '.join(why)}" for r in records if (why := record_problems(r))]
    if bad:  # a malformed record would make a broken CSV (ragged rows, wrong segments)
        raise WamrtError(f"cannot export (nothing written): {' | '.join(bad)}")
    if args.format == "json":
        data = json.dumps([msgspec.to_builtins(r) for r in records], indent=1).encode()
    else:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["id", "arm", "index", "x", "y", "z", "segment"])
        for r in records:
            for name, a in r.arms.items():
                guided_end = None if a.connect is None else len(a.points) - (len(a.original) - a.connect)
                for i, p in enumerate(a.points):
                    seg = "original" if a.cut is None or i < a.cut else ("guided" if i < (guided_end or 0) else "rest")
                    w.writerow([r.id, name, i, *(f"{v:.6f}" for v in p), seg])
        data = buf.getvalue().encode()
    path = atomic_write_bytes(args.out, data)
    print(f"exported {len(records)} trajectories to {path}")
    return 0


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    samples = sub.add_parser("samples", help="list, show and export stored trajectories")
    ssub = samples.add_subparsers(dest="samples_command", required=True, metavar="ACTION")

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--config", metavar="FILE", help="config file (its runtime.state_dir holds the store)")
        sp.add_argument("--store", metavar="DIR", help="state directory of the store (overrides the config)")

    ls = ssub.add_parser("list", help="one line per stored trajectory")
    common(ls)
    ls.add_argument("--kind", choices=["sample", "run", "learned"])
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=cmd_list)
    show = ssub.add_parser("show", help="one trajectory in detail")
    common(show)
    show.add_argument("id")
    show.add_argument("--json", action="store_true", help="the whole record")
    show.add_argument("--plot", metavar="FILE.png", help="also draw it over the bottles (top view) into this PNG")
    show.set_defaults(func=cmd_show)
    ex = ssub.add_parser("export", help="write trajectories to a JSON or CSV file")
    common(ex)
    ex.add_argument("ids", nargs="*", help="ids (default: all, or all of --kind)")
    ex.add_argument("--kind", choices=["sample", "run", "learned"])
    ex.add_argument("--format", choices=["json", "csv"], default="csv")
    ex.add_argument("--out", required=True, metavar="FILE")
    ex.set_defaults(func=cmd_export)
