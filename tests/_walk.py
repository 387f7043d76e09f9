"""Run recipes as ``python recipes/<name>.py <args>`` would, one case after another in this
one process (the imports, most of a recipe's start, are paid once), and write what each
printed and its exit status:

    python tests/_walk.py cases.json results.json

``cases.json``: ``[[recipe, [arg, ...]], ...]``. Each case runs its recipe file as
``__main__`` (``runpy``) with its own ``sys.argv``; what it writes to ``sys.stdout`` and
``sys.stderr`` is kept, with the message of a ``sys.exit("...")`` printed as the
interpreter prints it, and an exception that escapes as its traceback (what C code writes
straight to the file descriptors is not seen; the recipes' messages are Python's).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import runpy
import sys
import traceback
from pathlib import Path

from hydra.core.global_hydra import GlobalHydra

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def run_case(recipe: str, args: list[str]) -> dict:
    path = RECIPES / f"{recipe}.py"
    sys.argv = [str(path), *args]
    out, err = io.StringIO(), io.StringIO()
    affinity = os.sched_getaffinity(0)  # the bench recipes pin themselves to one core
    status: int | str = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            runpy.run_path(str(path), run_name="__main__")
        except SystemExit as exit_:
            status = 0 if exit_.code is None else exit_.code
            if isinstance(status, str):
                print(status, file=sys.stderr)
                status = 1
        except BaseException:  # a bug: kept as the traceback it would print
            traceback.print_exc()
            status = 1
        finally:
            GlobalHydra.instance().clear()
            os.sched_setaffinity(0, affinity)
    return {"recipe": recipe, "args": args, "status": status, "stdout": out.getvalue(),
            "stderr": err.getvalue()}


if __name__ == "__main__":
    cases_path, results_path = map(Path, sys.argv[1:3])  # each case sets its own sys.argv
    results = [run_case(recipe, list(args)) for recipe, args in json.loads(cases_path.read_text())]
    results_path.write_text(json.dumps(results, indent=1))
