"""Long fuzz run: >= 1,000 malformed inputs through the library and the command line.

Library calls run in a worker subprocess (one case at a time, restarted after a hang or a
death) that reports per case the outcome (ok / isfgrasp error / other exception), the wall
time and the growth of its resident memory (sampled every 5 ms) over the case. Command
lines run as ``python -m isfgrasp.cli ...`` subprocesses with outputs that already exist:
after a failed run they must be unchanged and no temporary file may be left.

Counted: crashes (an exception that is not isfgrasp's), hangs (no answer in --timeout s),
out-of-memory (MemoryError, a killed worker, or resident memory growing by over 1 GiB), rejections
slower than 2 s, command-line tracebacks or exit codes other than 0/2, error messages of
more than one line, outputs changed by a failed run.

    python benchmarks/bench_fuzz.py [--per-format 90] [--cli 160] [--seed 2026]

writes benchmarks/results/fuzz.md and fuzz.json.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "src"))

import fuzz_corpus as fc  # noqa: E402

PEAK_LIMIT = 1024**3
SLOW_REJECT_S = 2.0


def worker() -> None:
    """Read ``fmt<TAB>path<TAB>plan`` lines, answer one JSON line each."""
    import logging
    import threading
    import warnings

    logging.disable(logging.WARNING)
    warnings.simplefilter("ignore")
    # warm up (imports, the built-in gripper, the numba kernels) so that a case's time is
    # its own
    with tempfile.TemporaryDirectory() as tmp:
        box = fc.write_case(Path(tmp), "mesh.stl", fc.seed_files()["mesh.stl"])
        fc.run_library("mesh.stl", box, plan=True)
    page = os.sysconf("SC_PAGE_SIZE")

    def rss() -> int:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * page

    high = [0]

    def sample() -> None:  # the resident set every 5 ms: the peak of each case
        while True:
            high[0] = max(high[0], rss())
            time.sleep(0.005)

    threading.Thread(target=sample, daemon=True).start()
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        fmt, path, plan = line.rstrip("\n").split("\t")
        base = high[0] = rss()
        t0 = time.perf_counter()
        try:
            outcome, detail = fc.run_library(fmt, Path(path), plan=plan == "1")
        except MemoryError as exc:
            outcome, detail = "oom", str(exc)[:200]
        dt = time.perf_counter() - t0
        peak = max(high[0], rss()) - base
        print(json.dumps({"outcome": outcome, "detail": detail[:300], "s": dt, "peak": peak}),
              flush=True)


class Worker:
    def __init__(self) -> None:
        self.proc: subprocess.Popen[str] | None = None

    def start(self) -> None:
        env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, env=env)
        assert self.proc.stdout is not None
        self.proc.stdout.readline()  # the worker is warmed up

    def run(self, fmt: str, path: Path, plan: bool, timeout: float) -> dict[str, object]:
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        assert self.proc is not None and self.proc.stdin and self.proc.stdout
        self.proc.stdin.write(f"{fmt}\t{path}\t{int(plan)}\n")
        self.proc.stdin.flush()
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        if not ready:
            self.proc.kill()
            self.proc.wait()
            self.proc = None
            return {"outcome": "hang", "detail": f"no answer in {timeout:g} s", "s": timeout,
                    "peak": 0}
        line = self.proc.stdout.readline()
        if not line:  # the worker died (killed by the kernel's OOM killer, a segfault)
            code = self.proc.wait()
            self.proc = None
            return {"outcome": "oom" if code in (-9, 137) else "crash",
                    "detail": f"worker died with code {code}", "s": 0.0, "peak": 0}
        return dict(json.loads(line))

    def close(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()


SENTINEL = b"an output of an earlier run\n"


def cli_cases(folder: Path, corpus: list[tuple[str, bytes]], n: int) -> list[tuple[str, list[str]]]:
    """Command lines over corpus files and bad output paths."""
    box = fc.write_case(folder / "good", "mesh.stl", fc.seed_files()["mesh.stl"], "box")
    cases: list[tuple[str, list[str]]] = []
    for i, (fmt, data) in enumerate(corpus[:n]):
        path = fc.write_case(folder / f"cli{i}", fmt, data)
        if fmt.startswith(("mesh", "cloud")):
            args = ["plan", str(path), "--gripper", "groove-r10", "--samples", "2"]
        elif fmt in ("urdf", "gripper.toml"):
            args = ["plan", str(box), "--gripper", str(path), "--samples", "2"]
        elif fmt == "settings.toml":
            args = ["plan", str(box), "--gripper", "groove-r10", "--config", str(path)]
        else:
            args = (["plan", "--replan", str(path)] if i % 4 else
                    ["simulate", str(path), "--top", "1", "--no-margin"])
        cases.append((fmt, args))
    plain = ["plan", str(box), "--gripper", "groove-r10", "--samples", "2"]
    odd = folder / "odd"
    odd.mkdir(exist_ok=True)
    for _name, extra in [
        ("-o is a directory", ["-o", str(odd)]),
        ("-o under a regular file", ["-o", str(box / "x.json")]),
        ("-o under /proc", ["-o", "/proc/isfgrasp-fuzz.json"]),
        ("-o empty", ["-o", ""]),
        ("--image is a directory", ["--image", str(odd)]),
        ("-o and --image the same", ["-o", str(odd / "same"), "--image", str(odd / "same")]),
        ("newline in the object name", None),
        ("--seed -1", ["--seed", "-1"]),
        ("--samples 10**9", ["--samples", "1000000000"]),
        ("--samples x", ["--samples", "x"]),
        ("--density inf", ["--density", "inf"]),
        ("--friction nan", ["--friction", "nan"]),
        ("--mass -1", ["--mass", "-1"]),
        ("--scale 1e300", ["--scale", "1e300"]),
        ("unknown gripper", ["--gripper", "no-such-gripper"]),
        ("-v after the subcommand", ["-v", "-o", str(odd / "ok.json")]),
    ]:
        if extra is None:
            weird = odd / "a\nb.stl"
            weird.write_bytes(fc.seed_files()["mesh.stl"])
            cases.append(("path", ["plan", str(weird), "--gripper", "groove-r10",
                                   "--samples", "2", "-o", str(odd / "w.json")]))
        else:
            cases.append(("path", plain + extra))
    cases.append(("path", ["simulate", str(odd / "missing.json"), "--image", str(odd)]))
    return cases


def run_cli(args: list[str], folder: Path, timeout: float) -> dict[str, object]:
    out_dir = folder / f"out{abs(hash(tuple(args))) % 10**8}"
    out_dir.mkdir(parents=True, exist_ok=True)
    out, png = out_dir / "grasps.json", out_dir / "grasps.png"
    if "-o" not in args:
        args = [*args, "-o", str(out)]
    if "--image" not in args and args[0] == "plan":
        args = [*args, "--image", str(png)]
    out.write_bytes(SENTINEL)
    png.write_bytes(SENTINEL)
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    t0 = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "isfgrasp.cli", *args], capture_output=True,
                           text=True, timeout=timeout, env=env, cwd=out_dir)
    except subprocess.TimeoutExpired:
        return {"outcome": "hang", "s": timeout, "rc": None, "args": args}
    dt = time.perf_counter() - t0
    err = [ln for ln in p.stderr.splitlines() if ln.strip()]
    problems = []
    if p.returncode not in (0, 2):
        problems.append(f"exit {p.returncode}")
    if "Traceback" in p.stderr:
        problems.append("traceback")
    if p.returncode == 2:
        errors = [ln for ln in err if "error:" in ln]
        if len(errors) != 1 or err[-1] != errors[0]:
            problems.append("error not one last line")
    if p.returncode != 0:
        changed = [f.name for f in (out, png) if f.read_bytes() != SENTINEL]
        leftovers = [f.name for f in out_dir.iterdir() if f.name.startswith(".")]
        if changed:
            problems.append(f"outputs changed by a failed run: {changed}")
        if leftovers:
            problems.append(f"temporary files left: {leftovers}")
    return {"outcome": "bad" if problems else ("ok" if p.returncode == 0 else "error"),
            "problems": problems, "rc": p.returncode, "s": dt, "args": args,
            "last": err[-1][:300] if err else ""}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--worker", action="store_true")
    ap.add_argument("--per-format", type=int, default=90)
    ap.add_argument("--plan-every", type=int, default=6, help="plan on every n-th object file")
    ap.add_argument("--cli", type=int, default=160)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    if args.worker:
        worker()
        return
    t_start = time.time()
    load0 = os.getloadavg()
    corpus = fc.corpus(args.seed, args.per_format)
    results: list[dict[str, object]] = []
    w = Worker()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        objects = 0
        for i, (fmt, data) in enumerate(corpus):
            path = fc.write_case(folder / f"lib{i}", fmt, data)
            plan = False
            if fmt.startswith(("mesh", "cloud")):  # every n-th object file of any format
                objects += 1
                plan = objects % args.plan_every == 0
            r = w.run(fmt, path, plan, args.timeout)
            r.update(fmt=fmt, case=i, plan=plan)
            results.append(r)
            if r["outcome"] not in ("ok", "error") or (r["outcome"] == "error"
                                                       and float(r["s"]) > SLOW_REJECT_S):
                print(f"library case {i} {fmt}: {r['outcome']} {r['s']:.1f}s {r['detail']}",
                      flush=True)
        w.close()
        cli: list[dict[str, object]] = []
        write_results(results, cli, args, t_start, load0, planned=0)
        cli_corpus = fc.corpus(args.seed + 1, max(1, args.cli // len(fc.FORMATS) + 1))
        cases = cli_cases(folder, cli_corpus, args.cli)
        cases = cases[args.cli:] + cases[:args.cli]  # bad output paths and options first
        for fmt, cargs in cases:
            r = run_cli(cargs, folder, 180.0)
            r["fmt"] = fmt
            cli.append(r)
            if r["outcome"] in ("bad", "hang"):
                print(f"cli {fmt} {cargs[:4]}: {r}", flush=True)
            write_results(results, cli, args, t_start, load0, planned=len(cases))


def write_results(results: list[dict[str, object]], cli: list[dict[str, object]],
                  args: argparse.Namespace, t_start: float, load0: tuple[float, ...],
                  planned: int) -> None:
    """Write fuzz.json and fuzz.md (after the library part and after every command line, so
    an interrupted run keeps its figures)."""

    lib = Counter(str(r["outcome"]) for r in results)
    slow = [r for r in results if r["outcome"] == "error" and float(r["s"]) > SLOW_REJECT_S]
    big = [r for r in results if int(r["peak"]) > PEAK_LIMIT]  # type: ignore[call-overload]
    cli_count = Counter(str(r["outcome"]) for r in cli)
    tracebacks = sum("traceback" in r.get("problems", []) for r in cli)  # type: ignore
    clobbered = sum(any("changed" in p or "left" in p for p in r.get("problems", []))  # type: ignore
                    for r in cli)
    rejected = [float(r["s"]) for r in results if r["outcome"] == "error"]
    summary = {
        "inputs_library": len(results), "inputs_cli": len(cli), "seed": args.seed,
        "library": dict(lib), "cli": dict(cli_count),
        "crashes": lib["crash"], "hangs": lib["hang"] + cli_count["hang"],
        "ooms": lib["oom"] + len(big), "slow_rejections": len(slow),
        "cli_tracebacks": tracebacks,
        "cli_bad_exit_or_message": sum(bool(r.get("problems")) for r in cli) - clobbered,
        "outputs_changed_by_failed_runs": clobbered,
        "max_reject_s": max(rejected, default=0.0),
        "median_reject_s": sorted(rejected)[len(rejected) // 2] if rejected else 0.0,
        "max_peak_mib": max(int(r["peak"]) for r in results) / 1024**2,  # type: ignore
        "wall_s": time.time() - t_start, "load_start": load0, "load_end": os.getloadavg(),
    }
    out = REPO / "benchmarks" / "results"
    out.mkdir(parents=True, exist_ok=True)
    failures = [r for r in results if r["outcome"] not in ("ok", "error")] + \
        [r for r in cli if r["outcome"] in ("bad", "hang")]
    (out / "fuzz.json").write_text(json.dumps({"summary": summary, "failures": failures,
                                               "per_format": {f: dict(Counter(
                                                   str(r["outcome"]) for r in results
                                                   if r["fmt"] == f)) for f in fc.FORMATS}},
                                              indent=1) + "\n")
    per = "\n".join(f"| {f} | " + " | ".join(str(sum(1 for r in results if r["fmt"] == f
                                                    and r["outcome"] == o))
                                             for o in ("ok", "error", "crash", "hang", "oom"))
                    + " |" for f in fc.FORMATS)
    done = "" if len(cli) >= planned else f" (of {planned} planned; the run was stopped)"
    md = f"""# Fuzz run (benchmarks/bench_fuzz.py)

`python benchmarks/bench_fuzz.py --per-format {args.per_format} --cli {args.cli} \
--seed {args.seed}`:
{len(results)} malformed library inputs (every {args.plan_every}th mesh or cloud file also
planned on if it loads, 2 samples) and {len(cli)} command lines (corpus files, bad output paths and
options){done}, {summary['wall_s'] / 60:.0f} min wall time; load average
{load0[0]:.1f} at the start, {summary['load_end'][0]:.1f} at the end (2 cores, shared).

| figure | count (target 0) |
|---|---|
| crashes (exceptions other than isfgrasp's) | {summary['crashes']} |
| hangs (no answer in {args.timeout:g} s; CLI 180 s) | {summary['hangs']} |
| out of memory (MemoryError, killed, or resident memory + 1 GiB) | {summary['ooms']} |
| bad inputs rejected in more than {SLOW_REJECT_S:g} s | {len(slow)} |
| command-line tracebacks | {tracebacks} |
| command-line exit codes other than 0/2, or errors not one last line | {
    summary['cli_bad_exit_or_message']} |
| outputs changed (or temporary files left) by a failed run | {clobbered} |

Rejections: median {summary['median_reject_s'] * 1e3:.0f} ms, slowest
{summary['max_reject_s']:.2f} s; largest growth of resident memory in any case
{summary['max_peak_mib']:.0f} MiB. Library outcomes {dict(lib)}; command lines
{dict(cli_count)} (ok = exit 0, error = exit 2 with one line).

| format | ok | isfgrasp error | crash | hang | oom |
|---|---|---|---|---|---|
{per}
"""
    (out / "fuzz.md").write_text(md)



if __name__ == "__main__":
    main()
