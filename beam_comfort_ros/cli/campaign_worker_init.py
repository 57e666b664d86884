"""Imported first by the fork server of a campaign's local cluster
(:data:`.campaign.WORKER_PRELOAD`): the worker processes it forks ignore SIGINT.

A Ctrl-C in the terminal goes to every process of the foreground process group, the local
cluster's workers included. The campaign process handles it: it closes the cluster (which ends
the workers) and says how to resume. A worker that took it too would die in the middle of its
event loop and print Dask's tracebacks over the campaign's last lines. The fork server ignores
SIGINT itself and gives the processes it forks the handlers it had before it started serving,
which this import sets.

Only a ``python -c`` process (the fork server) is changed: imported anywhere else (a test, the
campaign process itself) this module does nothing, so that Ctrl-C keeps working there.
"""

from __future__ import annotations

import signal
import sys


def ignore_sigint_in_fork_server(argv: list[str]) -> bool:
    """Ignore SIGINT if ``argv`` is that of a ``python -c`` process; return whether it did."""
    if argv[:1] != ["-c"]:
        return False
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return True


ignore_sigint_in_fork_server(sys.argv)
