"""The Ray driver of ``rmi experiment --ray``: every unfinished training run of a grid as one Ray task.

``rmi experiment --ray ADDRESS`` writes the plan (``DIR/ray-plan.json``: the rmi binary, the
threads per run, the retry budget, and each run's folder and ``rmi train`` words) and runs
this file with the project's Python (``python -c <source> --plan PLAN --address ADDRESS``;
``python -m rmi_gym.experiment`` runs the same). It needs only Ray, not the compiled
``rmi_gym`` module, and the task function travels to the workers by value.

Each run is a task declaring ``num_cpus`` = threads per run. On its worker it starts
``rmi train`` as a child process, with ``--resume`` when the run folder holds a checkpoint
(a folder without one is emptied: it holds nothing finished), appends its output to the
run's ``train.log``, and when ``rmi train`` succeeds writes the run's ``done`` file
atomically. A task whose worker dies, or whose ``rmi train`` is killed by a signal, is
retried up to ``max_retries`` times and resumes from the last checkpoint; a run that fails
with an error is not retried (it would fail again) and is reported.

Run folders, the rmi binary and task files must be at the same paths on every node: a
shared filesystem. Events go to stdout as JSON lines: ``cluster``, ``done``, ``failed``.
"""

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import time

DONE = "done"


class RunInterrupted(Exception):
    """``rmi train`` was killed by a signal: retried, from the checkpoint."""


class RunFailed(Exception):
    """``rmi train`` ended with an error: not retried."""


def has_checkpoint(run_dir):
    """Whether the folder holds a checkpoint ``rmi train --resume`` continues from."""
    return any(
        os.path.isfile(os.path.join(run_dir, c, "state.json"))
        for c in ("checkpoint", "checkpoint.old")
    )


def begin_attempt(run_dir):
    """The Rust side's rule (``rmi::experiment::begin_attempt``): resume from a checkpoint,
    else empty the folder but for ``attempts.log``, which the attempt is appended to.
    Returns (resume, attempt)."""
    resume = has_checkpoint(run_dir)
    log = os.path.join(run_dir, "attempts.log")
    history = ""
    if os.path.isfile(log):
        with open(log) as f:
            history = f.read()
    if not resume and os.path.isdir(run_dir):
        shutil.rmtree(run_dir)
        os.makedirs(run_dir)
        with open(log, "w") as f:
            f.write(history)  # the attempts' history stays
    os.makedirs(run_dir, exist_ok=True)
    attempt = len(history.splitlines()) + 1
    with open(log, "a") as f:
        f.write(f"attempt {attempt}: ray on {socket.gethostname()} pid {os.getpid()} resume={str(resume).lower()}\n")
    return resume, attempt


def write_done(run_dir, wall_seconds, attempts, resumed):
    """Marks the run finished, atomically (the format of ``rmi::experiment::DoneMark``)."""
    tmp = os.path.join(run_dir, DONE + ".tmp")
    with open(tmp, "w") as f:
        json.dump({"wall_seconds": wall_seconds, "attempts": attempts, "resumed": resumed}, f)
    os.replace(tmp, os.path.join(run_dir, DONE))


def train_run(binary, run):
    """One run, on a worker: ``rmi train`` to the end (or resumed to it)."""
    run_dir = run["dir"]
    if os.path.isfile(os.path.join(run_dir, DONE)):
        return {"run": run["name"], "wall_seconds": 0.0, "attempts": 0, "skipped": True}
    resume, attempt = begin_attempt(run_dir)
    words = list(run["words"]) + (["--resume"] if resume else [])
    env = dict(os.environ)
    # rmi train ends with this worker (PR_SET_PDEATHSIG): no orphan races the retry.
    env["RMI_DIE_WITH_PARENT"] = str(os.getpid())
    start = time.monotonic()
    with open(os.path.join(run_dir, "train.log"), "ab") as log:
        p = subprocess.run(
            [binary, "train", *words],
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
        )
    wall = time.monotonic() - start
    if p.returncode < 0:
        raise RunInterrupted(f"{run['name']}: rmi train was killed by signal {-p.returncode}")
    if p.returncode != 0:
        tail = ""
        try:
            with open(os.path.join(run_dir, "train.log"), errors="replace") as f:
                errors = [l.strip() for l in f if l.startswith("error")]
            tail = errors[-1] if errors else ""
        except OSError:
            pass
        raise RunFailed(f"{run['name']}: rmi train exited with {p.returncode}: {tail} (see {run_dir}/train.log)")
    write_done(run_dir, wall, attempt, resume)
    return {"run": run["name"], "wall_seconds": wall, "attempts": attempt}


def emit(**event):
    print(json.dumps(event), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plan", required=True, help="ray-plan.json written by rmi experiment")
    ap.add_argument("--address", required=True, help="a Ray cluster address, or 'local' for a new one on 127.0.0.1")
    ap.add_argument("--cpus", type=int, default=os.cpu_count(), help="CPUs of a 'local' cluster")
    args = ap.parse_args(argv)
    with open(args.plan) as f:
        plan = json.load(f)

    import ray

    if __name__ != "__main__":
        # Imported as rmi_gym.experiment: send the task function by value, so that workers
        # need Ray only.
        ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    if args.address == "local":
        ray.init(
            address="local",
            num_cpus=args.cpus,
            _node_ip_address="127.0.0.1",
            include_dashboard=False,
            log_to_driver=False,
        )
    else:
        ray.init(address=args.address, log_to_driver=False)
    try:
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        per_node = max((n.get("Resources", {}).get("CPU", 0) for n in nodes), default=0)
        emit(event="cluster", cpus=ray.cluster_resources().get("CPU", 0), nodes=len(nodes))
        need = plan["threads_per_run"]
        if per_node < need:
            print(
                f"error: every run needs {need} CPUs on one node and the largest node of the cluster has {per_node}: "
                "pass a smaller --threads-per-run",
                file=sys.stderr,
            )
            return 2
        task = ray.remote(
            num_cpus=need,
            max_retries=plan["max_retries"],
            retry_exceptions=[RunInterrupted],
        )(train_run)
        refs = {}
        for run in plan["runs"]:
            refs[task.options(name=run["name"]).remote(plan["binary"], run)] = run
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for r in ready:
                run = refs[r]
                try:
                    result = ray.get(r)
                    emit(event="done", **result)
                except Exception as e:  # RayTaskError (RunFailed, RunInterrupted past its retries), worker death
                    emit(event="failed", run=run["name"], error=str(e).strip().splitlines()[-1])
    finally:
        ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
