"""Benchmark runs in several worker processes, spoken to in JSON lines (no pickle).

``run_in_workers(tasks, jobs, module, done)`` starts ``jobs`` processes of
``python -m MODULE --worker``; each reads one task (a JSON object) a line on stdin and answers
one JSON object a line on stdout (``serve`` is that loop: the module's ``--worker`` mode calls
it with its own run function). A task goes to whichever worker is free, so long and short runs
share the cores; ``done(task, result)`` is called in the calling thread as each finishes. A
worker that fails answers ``{"error": ...}`` and the whole run stops with that message; one
that dies is a ``RuntimeError`` naming its task. On any exit every worker is ended.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

Task = dict[str, Any]
Result = dict[str, Any]


def serve(run: Callable[[Task], Result]) -> None:
    """The worker's loop: a task a line in, a result a line out, until stdin closes."""
    # Results go to a private copy of stdout; anything a library prints goes to stderr, so
    # it cannot corrupt the answer stream.
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    for line in sys.stdin:
        try:
            result = run(json.loads(line))
        except Exception as exc:  # reported to the parent, which stops the run
            result = {"error": f"{type(exc).__name__}: {exc}"}
        answers.write(json.dumps(result) + "\n")
        answers.flush()


def run_in_workers(
    tasks: Sequence[Task], jobs: int, module: str, done: Callable[[Task, Result], None]
) -> None:
    todo: queue.Queue[Task] = queue.Queue()
    for task in tasks:
        todo.put(task)
    finished: queue.Queue[tuple[Task, Result] | BaseException] = queue.Queue()
    command = [sys.executable, "-m", module, "--worker"]
    procs = [
        subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        for _ in range(max(1, min(jobs, len(tasks))))
    ]

    def feed(proc: subprocess.Popen[str]) -> None:
        assert proc.stdin is not None and proc.stdout is not None
        try:
            while True:
                try:
                    task = todo.get_nowait()
                except queue.Empty:
                    return
                proc.stdin.write(json.dumps(task) + "\n")
                proc.stdin.flush()
                line = proc.stdout.readline()
                if not line:
                    raise RuntimeError(f"a worker died running {json.dumps(task)}")
                finished.put((task, json.loads(line)))
        except BaseException as exc:  # handed to the calling thread
            finished.put(exc)

    threads = [threading.Thread(target=feed, args=(p,), daemon=True) for p in procs]
    try:
        for t in threads:
            t.start()
        for _ in range(len(tasks)):
            item = finished.get()
            if isinstance(item, BaseException):
                raise item
            task, result = item
            if "error" in result:
                raise RuntimeError(f"{json.dumps(task)}: {result['error']}")
            done(task, result)
    finally:
        for p in procs:
            p.kill()
            p.wait()
