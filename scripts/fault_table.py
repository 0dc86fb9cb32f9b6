"""The fault table of docs/faults.md: crashes, concurrent runs, damaged files and ordinary mistakes,
each tried on generated data (alfredmat synth), with what the command did.

    python scripts/fault_table.py --work /tmp/faults --out docs/faults.md

Every case runs the real command line (`python -m alfredmat ...`) in a subprocess and records its exit
code and the last line it printed on stderr; a Python traceback anywhere is a failure of the case. The
cases about numbers compare the evaluation's records with an uninterrupted run's. Nothing here needs
the real ALFRED data; the read-only cases need `unshare -rm` (a user and mount namespace) and are
listed as skipped without it. A few minutes on two cores.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from alfredmat.evaluate.records import RunDir

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "alfredmat"]
WORK = ["/nonexistent"]  # the scratch directory, written as $WORK in the table


@dataclass
class Outcome:
    """One row of the table."""

    command: str
    tried: str
    code: int | None
    said: str
    ok: bool


def sh(args: list[str], *, timeout: int = 600, prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    """Run the command line; PYTHONPATH is this checkout."""
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}
    return subprocess.run([*(prefix or []), *CLI, *args], capture_output=True, text=True, timeout=timeout, env=env)


def last_line(p: subprocess.CompletedProcess) -> str:
    lines = [ln.strip() for ln in p.stderr.splitlines() if ln.strip()]
    return lines[-1] if lines else "(nothing on stderr)"


def records(eval_dir: Path) -> list[str]:
    """The episode records of an evaluation, canonical and sorted (the comparison of two runs)."""
    f = eval_dir / "episodes.jsonl"
    out = []
    for line in f.read_bytes().splitlines() if f.exists() else []:
        try:
            out.append(json.dumps(json.loads(line), sort_keys=True))
        except ValueError:
            out.append("<torn line>")
    return sorted(out)


def counted(eval_dir: Path) -> int:
    res = RunDir(eval_dir).results()
    return res["results"]["all"]["success"]["num_evals"] + len(res["errors"])


class Faults:
    """The generated data, the reference run and the cases."""

    def __init__(self, work: Path) -> None:
        self.w = work
        self.rows: list[Outcome] = []
        self.has_unshare = shutil.which("unshare") is not None and subprocess.run(
            ["unshare", "-rm", "true"], capture_output=True).returncode == 0

    # --- data ---------------------------------------------------------------------------------------
    def setup(self) -> None:
        w = self.w
        shutil.rmtree(w, ignore_errors=True)
        w.mkdir(parents=True)
        for args in (["synth", "--out", str(w / "alfred"), "--scenes", "4", "--episodes-per-scene", "3", "--seed", "1"],
                     ["synth", "--out", str(w / "other"), "--scenes", "4", "--episodes-per-scene", "3", "--seed", "2"],
                     ["preprocess", "--alfred-root", str(w / "alfred"), "--out", str(w / "shards"), "--workers", "1"],
                     ["train", "--shards", str(w / "shards/train"), "--out", str(w / "run"), "--lm", "tiny",
                      "--max-steps", "2", "--no-progress"],
                     self.eval_args(w / "reference")):
            p = sh(args)
            if p.returncode != 0:
                raise SystemExit(f"setup failed: alfredmat {' '.join(args)}\n{p.stderr}")

    def eval_args(self, out: Path, *extra: str) -> list[str]:
        return ["eval", "--policy", "expert", "--split", "train", "--alfred-root", str(self.w / "alfred"),
                "--out", str(out), "--no-progress", *extra]

    def copy_run(self, name: str) -> Path:
        dst = self.w / name
        shutil.copytree(self.w / "run", dst, ignore=shutil.ignore_patterns("eval"))
        cfg = dst / "config.toml"
        cfg.write_text(cfg.read_text().replace(str(self.w / "run"), str(dst)))
        return dst

    def checkpoint(self, run: Path) -> Path:
        return next(run.glob("checkpoints/step_*/checkpoint.pt"))

    # --- recording ----------------------------------------------------------------------------------
    def one_line(self, command: str, tried: str, args: list[str], code: int = 2, also: Callable[[], bool] | None = None,
                 prefix: list[str] | None = None) -> None:
        """A case whose right outcome is one `Error:` line and exit `code` (and `also`, when given)."""
        p = sh(args, prefix=prefix)
        ok = p.returncode == code and "Traceback" not in p.stderr and last_line(p).startswith("Error:")
        ok = ok and (also() if also is not None else True)
        self.rows.append(Outcome(command, tried, p.returncode, last_line(p), ok))

    def add(self, command: str, tried: str, code: int | None, said: str, ok: bool) -> None:
        self.rows.append(Outcome(command, tried, code, said, ok))

    # --- the cases ----------------------------------------------------------------------------------
    def numbers(self) -> None:
        """Crash, torn line, concurrent runs, duplicates: the records must equal the reference's."""
        w, ref = self.w, records(self.w / "reference")
        # a torn last line: the process died mid-write
        torn = w / "torn"
        shutil.copytree(w / "reference", torn)
        data = (torn / "episodes.jsonl").read_bytes()
        cut = data.rstrip(b"\n").rfind(b"\n") + 1 + 40
        (torn / "episodes.jsonl").write_bytes(data[:cut])
        (torn / "results.json").unlink()
        p = sh(self.eval_args(torn))
        same = records(torn) == ref and counted(torn) == len(ref)
        self.add("eval", "episodes.jsonl's last line torn (cut 40 bytes into it), then rerun", p.returncode,
                 f"{counted(torn)} episodes counted, records {'equal' if same else 'DIFFER from'} the uninterrupted "
                 f"run's ({len(ref)})", p.returncode == 0 and same)
        # kill -9 mid-run, then rerun (the lock it held is stale)
        killed = w / "killed"
        env = {**os.environ, "PYTHONPATH": str(REPO)}
        proc = subprocess.Popen([*CLI, *self.eval_args(killed)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=env)
        deadline = time.time() + 60
        while time.time() < deadline and len(records(killed)) < 3:
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        before = len(records(killed))
        p = sh(self.eval_args(killed))
        same = records(killed) == ref
        self.add("eval", f"kill -9 after {before} episodes (its lock left behind), then rerun", p.returncode,
                 f"{counted(killed)} episodes, records {'equal' if same else 'DIFFER from'} the uninterrupted run's; "
                 + last_line(p)[:90], p.returncode == 0 and same)
        # two evaluations into one --out at the same time
        both = w / "both"
        procs = [subprocess.Popen([*CLI, *self.eval_args(both)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                  text=True, env=env) for _ in range(2)]
        outs = [(q.wait(), q.stderr.read()) for q in procs]
        codes = sorted(c for c, _ in outs)
        said = next((e.strip().splitlines()[-1] for c, e in outs if c != 0 and e.strip()), "both finished")
        same = records(both) == ref and counted(both) == len(ref)
        self.add("eval", "two evaluations into one --out started together", None,
                 f"exit codes {codes}; {said[:110]}; records {'equal' if same else 'DIFFER from'} the uninterrupted "
                 "run's", same and all("Traceback" not in e for _, e in outs))
        # duplicates written by an older alfredmat (no lock)
        dup = w / "dup"
        shutil.copytree(w / "reference", dup)
        data = (dup / "episodes.jsonl").read_bytes()
        (dup / "episodes.jsonl").write_bytes(data + data)
        (dup / "results.json").unlink()
        p = sh(self.eval_args(dup))
        self.add("eval", "every episode twice in episodes.jsonl (written before the lock existed), rerun",
                 p.returncode, f"{counted(dup)} episodes counted of {len(ref)}; " + last_line(p)[:100],
                 p.returncode == 0 and counted(dup) == len(ref))
        # the run was trained on another root
        out = w / "ev-other"
        self.one_line("eval", "a run trained on one generated root, evaluated on another (same scene numbers)",
                      ["eval", "--run", str(w / "run"), "--split", "unseen", "--alfred-root", str(w / "other"),
                       "--out", str(out), "--no-progress"], also=lambda: not out.exists())
        self.one_line("train", "--perturb \"\" (an empty shell variable)",
                      ["train", "--shards", str(w / "shards/train"), "--out", str(w / "t-empty"), "--perturb", ""],
                      also=lambda: not (w / "t-empty").exists())

    def damaged(self) -> None:
        """Damaged checkpoints, shards and config files."""
        w = self.w
        for name, damage in (("truncated", lambda b: b[: len(b) // 2]), ("random bytes", lambda b: os.urandom(len(b))),
                             ("empty", lambda b: b"")):
            run = self.copy_run(f"ckpt-{name.replace(' ', '-')}")
            ck = self.checkpoint(run)
            ck.write_bytes(damage(ck.read_bytes()))
            self.one_line("eval", f"{name} checkpoint", ["eval", "--run", str(run), "--split", "unseen",
                                                         "--alfred-root", str(w / "alfred"), "--no-progress"],
                          also=lambda run=run: not (run / "eval").exists())
            self.one_line("viz", f"{name} checkpoint", ["viz", "--run", str(run), "--split", "unseen", "--index", "0",
                                                        "--alfred-root", str(w / "alfred"), "--out", str(w / "viz")])
            self.one_line("train --resume", f"{name} checkpoint", ["train", "--out", str(run), "--resume",
                                                                   "--no-progress"])
        bad = w / "shards-bad"
        shutil.copytree(w / "shards", bad)
        for split in ("train", "valid_unseen"):
            f = next((bad / split).glob("subgoals-*.parquet"))
            b = bytearray(f.read_bytes())
            mid = len(b) // 2
            b[mid:mid + 64] = os.urandom(64)
            f.write_bytes(bytes(b))
        self.one_line("train", "a corrupt Parquet page (64 random bytes in a subgoals shard)",
                      ["train", "--shards", str(bad / "train"), "--out", str(w / "t-bad"), "--lm", "tiny",
                       "--max-steps", "1", "--no-progress"])
        self.one_line("eval", "a corrupt Parquet page in the --shards of the teacher-forced F1",
                      ["eval", "--run", str(w / "run"), "--split", "unseen", "--alfred-root", str(w / "alfred"),
                       "--shards", str(bad / "valid_unseen"), "--inventory", str(w / "shards/inventory.json"),
                       "--out", str(w / "ev-badshards"), "--no-progress"])
        run = self.copy_run("garbage-config")
        (run / "config.toml").write_bytes(os.urandom(300))
        out = w / "ev-garbage"
        self.one_line("eval", "the run's config.toml is random bytes",
                      ["eval", "--run", str(run), "--split", "unseen", "--alfred-root", str(w / "alfred"),
                       "--out", str(out), "--no-progress"], also=lambda: not out.exists())
        self.one_line("viz", "the run's config.toml is random bytes",
                      ["viz", "--run", str(run), "--split", "unseen", "--index", "0", "--alfred-root", str(w / "alfred"),
                       "--out", str(w / "viz-garbage")])
        self.one_line("report", "the run's config.toml is random bytes", ["report", str(run), "--out", str(w / "rep-g")])

    def mistakes(self) -> None:
        """Outputs that cannot be written, and ordinary mistakes."""
        w = self.w
        f = w / "a-file"
        f.write_text("not a directory\n")
        ready = self.copy_run("for-report")
        shutil.copytree(w / "reference", ready / "eval" / "valid_unseen")
        cases = {
            "synth": ["synth", "--out", "{out}", "--scenes", "2", "--episodes-per-scene", "1"],
            "preprocess": ["preprocess", "--alfred-root", str(w / "alfred"), "--out", "{out}", "--workers", "1",
                           "--splits", "valid_unseen"],
            "train": ["train", "--shards", str(w / "shards/train"), "--out", "{out}", "--lm", "tiny", "--max-steps", "1",
                      "--no-progress"],
            "eval": self.eval_args(Path("{out}")),
            "report": ["report", str(ready), "--out", "{out}"],
            "report --archive": ["report", str(ready), "--out", str(w / "rep-ok"), "--archive", "{out}"],
            "grid": ["grid", "--out", "{out}", "--shards", str(w / "shards"), "--alfred-root", str(w / "alfred"),
                     "--perturb", "none", "--train-args", "--lm tiny --max-steps 1"],
        }
        for cmd, args in cases.items():
            if self.has_unshare:
                ro = w / f"ro-{cmd.replace(' ', '')}"
                ro.mkdir()
                script = f"mount -t tmpfs -o ro tmpfs {ro} && exec \"$@\""
                self.one_line(cmd, "--out on a read-only file system",
                              [a.replace("{out}", str(ro / "out")) for a in args],
                              prefix=["unshare", "-rm", "sh", "-c", script, "sh"])
            else:
                self.add(cmd, "--out on a read-only file system", None, "skipped: no `unshare -rm` here", True)
            if cmd != "synth":
                self.one_line(cmd, "--out is a regular file", [a.replace("{out}", str(f)) for a in args])
        self.one_line("report", "given an evaluation directory", ["report", str(w / "reference"), "--out",
                                                                  str(w / "rep-e")])
        p = sh(["grid", "--out", str(w / "g"), "--shards", str(w / "shards"), "--alfred-root", str(w / "alfred"),
                "--perturb", "none", "--launcher", "submitit", "--cluster", "slurm", "--dry-run"])
        has_sbatch = shutil.which("sbatch") is not None
        self.add("grid", "--launcher submitit --cluster slurm --dry-run" + (" (sbatch exists here)" if has_sbatch else
                                                                            ", no sbatch on this machine"),
                 p.returncode, last_line(p), p.returncode == 0 and (has_sbatch or "sbatch" in last_line(p)))
        self.one_line("train", "--alpha 0 (out of range)", ["train", "--shards", str(w / "shards/train"), "--out",
                                                            str(w / "t0"), "--alpha", "0"],
                      also=lambda: True)
        self.one_line("eval", "--every 0 (out of range)", self.eval_args(w / "e0", "--every", "0"))


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True,
                              check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO,
                               capture_output=True, text=True).stdout.strip()
        return head + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def render(rows: list[Outcome], argv: list[str], seconds: float) -> str:
    def cell(s: str) -> str:
        return s.replace(WORK[0], "$WORK").replace("|", "\\|").replace("\n", " ")

    lines = ["# Fault table", "",
             f"Produced by `python scripts/fault_table.py {' '.join(argv)}` at commit {commit()}, on data generated "
             f"by `alfredmat synth` (nothing downloaded), in {seconds:.0f} s. Each row ran the command line in a "
             "subprocess; *said* is the last line it printed on stderr (or what the records showed). *as "
             "documented* is yes when the exit code and the message are what "
             "[getting-started.md](getting-started.md#when-something-goes-wrong) promises (one `Error:` line, "
             "exit 2, no traceback; for the evaluation cases: each episode counted once, the records equal to an "
             "uninterrupted run's).", "",
             "| command | what was tried | exit | said | as documented |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r.command}` | {cell(r.tried)} | {'' if r.code is None else r.code} | {cell(r.said)} | "
                     f"{'yes' if r.ok else '**no**'} |")
    passed = sum(r.ok for r in rows)
    lines += ["", f"{passed} of {len(rows)} cases as documented.", ""]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/alfredmat-faults", help="scratch directory (emptied first)")
    ap.add_argument("--out", default="docs/faults.md", help="the markdown table to write")
    args = ap.parse_args()
    t0 = time.time()
    WORK[0] = str(Path(args.work).resolve())
    f = Faults(Path(WORK[0]))
    f.setup()
    f.numbers()
    f.damaged()
    f.mistakes()
    Path(args.out).write_text(render(f.rows, sys.argv[1:], time.time() - t0))
    bad = [r for r in f.rows if not r.ok]
    for r in bad:
        print(f"not as documented: {r.command}: {r.tried}: exit {r.code}: {r.said}", file=sys.stderr)
    print(f"{len(f.rows) - len(bad)} of {len(f.rows)} cases as documented -> {args.out}")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
