"""``gaitwise train``: train the per-gait classifier bank and save it as the default model."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

# Start-up time: the work's imports are inside run(), so `gaitwise --help` and the other
# commands never load what this one needs (numpy, scikit-learn, mcap, rerun...).


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the per-gait terrain classifiers (from recordings or a simulated set)",
        description="Train one terrain classifier per gait (thesis Fig 5-2, Algorithm 1): "
        "packets of each gait are standardised, reduced by PCA and clustered without labels "
        "by the time-dependent cost. From --recordings (any: simulated, replayed, imported "
        "from ROS 2, recorded live) no ground truth is needed or used: the clusters are "
        "'terrain 1..K' (K chosen from the data, or --terrains) until --label names them; "
        "a recording's /robot/truth, if any, only scores the result. Speed and energy per "
        "metre are measured per (cluster, gait) and stored with the model. The simulated "
        "set (without --recordings, or --simulated) names clusters from its true labels. "
        "The bank, the per-gait trust of the Bayes filter and the model hash are written to "
        "-o (default: the models folder's default.json, which the console loads).",
    )
    p.add_argument(
        "--recordings",
        nargs="+",
        metavar="MCAP",
        default=None,
        help="recordings to train from, without ground truth (any truth only scores)",
    )
    p.add_argument(
        "--terrains",
        type=int,
        default=None,
        metavar="K",
        help="clusters per gait, 1 or more (default: chosen from the data, 1 where even 2 "
        "fail the K criterion; --recordings only)",
    )
    p.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="[N/]START:END=NAME",
        help="name the cluster holding most of seconds START..END of the N-th recording "
        "(default 1st), e.g. 30:55=dry_sand; repeatable",
    )
    p.add_argument(
        "--packets",
        choices=("cycle", "window"),
        default=None,
        help="one packet per leg cycle (default; needs the reference leg's encoder) or per "
        "time window of --window-s seconds, for robots without a leg phase (wheeled, "
        "IMU-only logs such as import-csv's); the model stores it and the console cuts "
        "packets the same way (--recordings only)",
    )
    p.add_argument(
        "--window-s",
        type=float,
        default=None,
        metavar="S",
        help="window length in seconds for --packets window, in (0, 60] (default 1.0)",
    )
    p.add_argument(
        "--window-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="rate of the grid each window is resampled on, for --packets window, in (0, "
             "1000] Hz (default: the slowest recording's frame rate, at least 50 Hz and at "
             "most 500 Hz, so a fast IMU keeps its vibration above 20 Hz); stored in the model",
    )
    p.add_argument(
        "--single-gait",
        action="store_true",
        help="accept recordings that walk one gait only (the model can identify terrain "
        "but never switch gait)",
    )
    p.add_argument(
        "--simulated",
        action="store_true",
        help="train on the simulated training set (the default without --recordings)",
    )
    p.add_argument(
        "--classifier",
        choices=("linear", "knn"),
        default="linear",
        help="per-gait classifier: linear (softmax) or knn (k = 3); default linear",
    )
    p.add_argument(
        "--components",
        type=int,
        default=None,
        metavar="NF",
        help="PCA features per gait (default: 2 for leg-cycle packets, the thesis; 4 for "
        "--packets window)",
    )
    p.add_argument(
        "--axes",
        choices=("variance", "persistence"),
        default=None,
        help="which principal axes the features keep: the largest by variance (the thesis) "
        "or the most persistent in time within runs (default: variance)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the simulated set and the training (default GAITWISE_SEED or 0)",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        metavar="PATH",
        help="model file to write (default: <models dir>/default.json)",
    )
    p.add_argument(
        "--models-dir",
        type=Path,
        default=None,
        metavar="DIR",
        help="models folder (default GAITWISE_MODELS_DIR, else the per-user cache folder)",
    )
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from backend.core.settings import load_settings
    from backend.models.store import default_model_path, save_bank
    from backend.models.training import train_from_recordings, train_simulated

    if args.recordings and args.simulated:
        raise ValueError("give either --recordings or --simulated, not both")
    if args.components is not None and args.components < 1:
        raise ValueError(f"--components must be >= 1, got {args.components}")
    settings = load_settings(seed=args.seed, models_dir=args.models_dir)
    from backend.models.learn import parse_label

    if not args.recordings:
        given = [flag for flag, value in (
            ("--terrains", args.terrains is not None), ("--label", bool(args.label)),
            ("--single-gait", args.single_gait), ("--packets", args.packets is not None),
            ("--window-s", args.window_s is not None),
            ("--window-rate", args.window_rate is not None), ("--axes", args.axes is not None))
            if value]
        if given:
            raise ValueError(f"{' and '.join(given)} {'needs' if len(given) == 1 else 'need'} "
                             "--recordings (the simulated set has its own terrains)")
    packets, window_s = _packet_options(args)
    _check_components(args.components, packets)
    labels = [parse_label(t) for t in args.label]
    if args.recordings:
        seen: dict[Path, str] = {}  # resolved path -> as first given
        for r in args.recordings:
            first = seen.get(Path(r).resolve())
            if first is not None:
                raise ValueError(f"--recordings: {r} is given twice"
                                 + (f" (as {first})" if first != r else "")
                                 + ": each recording trains once")
            seen[Path(r).resolve()] = r
        dirs = [r for r in args.recordings if Path(r).is_dir()]
        if dirs:
            raise ValueError(f"--recordings {', '.join(dirs)}: a directory; give recording "
                             f"files (.mcap), e.g. {Path(dirs[0]) / '*.mcap'}")
        missing = [r for r in args.recordings if not Path(r).is_file()]
        if missing:
            raise FileNotFoundError(f"no such recording: {', '.join(missing)}")
    out = args.output if args.output is not None else default_model_path(settings)
    # Progress goes to stderr (a bar on a terminal, else a line every ~10 %), so stdout
    # stays clean for the table or the --json summary.
    show_bar = True
    t0 = time.perf_counter()
    if args.recordings:
        bank = train_from_recordings(
            args.recordings,
            classifier=args.classifier,
            seed=settings.seed,
            progress=show_bar,
            n_components=args.components,
            n_terrains=args.terrains,
            labels=labels,
            packets=packets,
            window_s=window_s,
            window_rate_hz=_window_rate(args, packets),
            select=args.axes,
            min_gaits=1 if args.single_gait else 2,
        )
        source = "recordings"
        _check_gaits(bank, single_gait=args.single_gait)
    else:
        bank = train_simulated(
            classifier=args.classifier,
            seed=settings.seed,
            progress=show_bar,
            n_components=2 if args.components is None else args.components,
        )
        source = "simulated"
    elapsed = time.perf_counter() - t0
    digest = save_bank(bank, out)
    trust = getattr(bank, "trust", {})
    summary = {
        "path": str(out),
        "model_hash": digest,
        "source": source,
        "classifier": args.classifier,
        "n_components": getattr(bank, "training", {}).get("n_components", args.components),
        "axes": getattr(bank, "training", {}).get("axes", "variance"),
        "packets": packets,
        "window_s": window_s if packets == "window" else None,
        "window_rate_hz": getattr(bank, "training", {}).get("window_rate_hz"),
        "seed": settings.seed,
        "train_s": round(elapsed, 2),
        "gaits": {
            g: {
                "terrains": list(bank.model(g).terrains),
                "n_train": (bank.model(g).info or {}).get("n_train"),
                "train_accuracy": (bank.model(g).info or {}).get("train_accuracy"),
                "temperature": trust[g].temperature if g in trust else None,
            }
            for g in bank.gaits
        },
        "skipped": dict(bank.skipped),
    }
    notes = getattr(bank, "training", {}) or {}
    if source == "recordings":
        summary.update({k: notes.get(k) for k in ("k_criterion", "k_scan", "labels", "score",
                                                  "properties", "speed_source", "power_source",
                                                  "recordings_without_power",
                                                  "cross_gait")})
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"classifier bank ({args.classifier}, {source}) in {elapsed:.1f} s")
    for col in ("gait", "terrains", "packets", "train accuracy", "temperature"):
        table.add_column(col)
    for g, info in summary["gaits"].items():  # type: ignore[union-attr]
        acc = info["train_accuracy"]
        temp = info["temperature"]
        table.add_row(
            g,
            ", ".join(info["terrains"]),
            str(info["n_train"]),
            "-" if acc is None else f"{100 * acc:.1f} %",
            "-" if temp is None else f"{temp:.2f}",
        )
    console = Console()
    console.print(table)
    for g, why in bank.skipped.items():
        console.print(f"skipped gait {g}: {why}")
    if source == "recordings":
        _print_unsupervised(console, bank, notes)
    console.print(f"saved {out}  (model hash {digest[:12]})")
    return 0


def _packet_options(args: argparse.Namespace) -> tuple[str, float]:
    """(packets, window_s) from --packets / --window-s, checked with the flags' names."""
    packets = args.packets or "cycle"
    w = _window_option(args.window_s, "--window-s", packets, "have no window length", 60.0,
                       "seconds")
    return packets, 1.0 if w is None else w


def _window_rate(args: argparse.Namespace, packets: str) -> float | None:
    """--window-rate, checked with the flag's name (None: picked from the recordings)."""
    return _window_option(args.window_rate, "--window-rate", packets, "are not resampled",
                          1000.0, "Hz")


def _window_option(value: float | None, flag: str, packets: str, why: str, most: float,
                   unit: str) -> float | None:
    """A window flag's value in (0, most], or None if not given; it needs --packets window
    (leg-cycle packets ``why``)."""
    if value is None:
        return None
    if packets != "window":
        raise ValueError(f"{flag} needs --packets window (leg-cycle packets {why})")
    v = float(value)
    if not (v == v and 0.0 < v <= most):  # NaN fails the first test
        raise ValueError(f"{flag} must be in (0, {most:g}] {unit}, got {value:g}")
    return v


def _check_components(components: int | None, packets: str) -> None:
    """--components within the values of one packet, before any reading (else the features
    refuse it only after the recordings are read and cut)."""
    from pipeline.packets import N_SENSORS, Packetizer
    from pipeline.windows import WINDOW_STATS

    if components is None:
        return
    columns = Packetizer().n_samples if packets == "cycle" else len(WINDOW_STATS)
    n_values = N_SENSORS * columns
    if components > n_values:
        raise ValueError(f"--components must be at most {n_values}, the values of one "
                         f"{'leg-cycle' if packets == 'cycle' else 'window'} packet, got "
                         f"{components}")


def _check_gaits(bank: Any, *, single_gait: bool) -> None:
    """One trained gait cannot adapt: refuse unless --single-gait says that is intended (the
    trainer refused recordings of one gait before clustering; this is the case of a second
    gait walked but too short to train)."""
    from backend.models.training import one_gait_refusal
    from pipeline.windows import PACKET_WORDS

    if len(bank.gaits) >= 2 or single_gait:
        return
    gait = bank.gaits[0]
    n = (bank.model(gait).info or {}).get("n_train")
    word = PACKET_WORDS.get(str((getattr(bank, "training", None) or {}).get("packets")), "cycles")
    others = "; ".join(f"gait {g}: {why}" for g, why in bank.skipped.items())
    raise ValueError(one_gait_refusal(gait, f"{n} {word}",
                                      others or "the recordings walk no other gait"))


def _print_unsupervised(console: Any, bank: Any, notes: dict[str, Any]) -> None:
    from pipeline.windows import PACKET_WORDS

    word = PACKET_WORDS.get(str(notes.get("packets")), "cycles")
    if notes.get("packets") == "window" and notes.get("window_rate_hz"):
        console.print(f"windows: {notes.get('window_s'):g} s, resampled on a "
                      f"{notes['window_rate_hz']:g} Hz grid")
    console.print(f"K criterion: {notes.get('k_criterion')}")
    for g, scan in (notes.get("k_scan") or {}).items():
        k = len(bank.model(g).class_names)
        if scan is None:
            console.print(f"  {g}: K = {k} (--terrains)")
            continue
        values = ", ".join(f"K={s['k']}: dwell {s['min_dwell']:.1f}, share "
                           f"{100 * s['min_share']:.0f} %{'' if s['passed'] else ' (fails)'}"
                           for s in scan)
        one = "; one terrain: no two stretches of ground to tell apart" if k == 1 else ""
        console.print(f"  {g}: chose K = {k}  [{values}]{one}")
    for lab in notes.get("labels") or []:
        where = ", ".join(f"{g} cluster {v['cluster'] + 1} ({100 * v['share']:.0f} % of "
                          f"{v['cycles']} {word})" for g, v in lab["named"].items())
        n = f"{lab['recording'] + 1}/" if len(notes.get("recordings") or []) > 1 else ""
        console.print(f"label {n}{lab['start_s']:g}:{lab['end_s']:g} s = {lab['name']}: "
                      f"{where}")
    cross = notes.get("cross_gait") or {}
    links = cross.get("links") or []
    medium = cross.get("medium_changes") or 0
    between = (f"; {medium} between walking and swimming not counted, the ground changed there"
               if medium else "")
    why_none = ("every gait switch was between walking and swimming"
                if medium and not cross.get("switches")
                else "the recordings switch gait too rarely")
    console.print(f"same ground across gaits ({cross.get('switches', 0)} gait switches"
                  f"{between}): "
                  + ("; ".join(
                      f"{lk['a']['gait']} cluster {lk['a']['cluster'] + 1} = {lk['b']['gait']} "
                      f"cluster {lk['b']['cluster'] + 1} ({lk['switches']} switches, "
                      f"confidence {lk['confidence']:.2f})" for lk in links)
                     or f"none linked ({why_none}): each gait's clusters keep their own names"))
    score = notes.get("score")
    if score:
        per = ", ".join(f"{g} {100 * v['accuracy']:.1f} %" for g, v in score["gaits"].items())
        console.print(f"accuracy {100 * score['accuracy']:.1f} % (Hungarian; {per}; k-means on "
                      f"the same features {100 * score['kmeans_accuracy']:.1f} %) — scored "
                      f"against {score['against']}, not used to train")
        links = score.get("cross_gait_links")
        if links:
            console.print(f"cross-gait links on the same true terrain: "
                          f"{links['same_true_terrain']} of {links['links']}")
    lacking = []
    if notes.get("speed_source") is None:
        lacking.append("speed (the only speed source is /robot/truth, the simulator's), so "
                       "no energy per metre either")
    # (a model trained before this was noted measured power from every log)
    no_power = notes.get("recordings_without_power") or []
    if no_power:
        where = ("every recording" if len(no_power) == len(notes.get("recordings") or [])
                 else ", ".join(no_power))
        lacking.append(f"power (the battery's voltage and current read 0 in {where})")
    if lacking:
        console.print(f"not measured per terrain ({word} counted all the same): "
                      + "; ".join(lacking))
