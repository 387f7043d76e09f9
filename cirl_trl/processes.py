"""The context the project's worker pools start their processes from.

A spawned worker imports torch, tensordict, torchrl, highway-env and the towns again before
it does anything: 5-8 s of a core each on this machine, paid again by every pool. A fork
server imports them once, when the first pool starts; every worker is then forked from it,
with the modules loaded. The server is a fresh process that has run no threads, so its
children avoid what makes a plain fork unsafe (the parent's OpenMP pool and collector
threads); like spawned workers, they get their work by pickle.

The server is stopped and waited for when the process exits: the workers are its children,
not the process's, so only then does their CPU time reach whoever waits for this process
(a pipeline stage's ``cpu_s``).
"""

from __future__ import annotations

import atexit
import functools
import multiprocessing
from multiprocessing import forkserver
from multiprocessing.context import BaseContext

# the modules whose functions the pools run, and with them everything a worker imports
PRELOADED = ("cirl_trl.evaluation.episodes", "cirl_trl.evaluation.videos",
             "cirl_trl.modular.perception_data")


@functools.cache
def _stop_fork_server_at_exit() -> None:
    # ForkServer._stop closes the server's "alive" pipe and waits for it (CPython's own
    # tests stop it so); at exit it has reaped the workers the pools joined
    atexit.register(forkserver._forkserver._stop)


def worker_context() -> BaseContext:
    """The fork server's context, its server preloading ``PRELOADED`` (where it is not
    running yet; once started it keeps what it has) and waited for at exit."""
    _stop_fork_server_at_exit()
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(list(PRELOADED))
    return context


__all__ = ["PRELOADED", "worker_context"]
