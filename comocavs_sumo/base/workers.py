"""Worker processes of one machine (one SUMO each): single-threaded, gone with their parent, stoppable at once.

The evaluation's seeds (:mod:`comocavs_sumo.evaluation.runner`) and the imitation's episodes
(:mod:`comocavs_sumo.learning.imitation`) run in such a pool.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

MAX_WORKERS = 256
"""The most worker processes a config may ask for (one SUMO each): more than any machine of the project's kind has
cores, and few enough that a typo (``n_workers: 20000``) is refused instead of forking a machine to a halt."""
PARENT_CHECK_S = 0.5
"""How often a worker process checks that the process that started it is still there."""


def single_threaded_worker() -> None:
    """One torch thread per worker process: with several processes on few cores, torch's own threads
    spin against each other and made a policy's decision 10-20 times slower (measured). (torch is imported here, not
    with the module, so that a command that runs no policy in its own process never imports it.)"""
    import torch

    torch.set_num_threads(1)


def init_worker(parent: int) -> None:
    """A worker process of :func:`worker_pool`: single-threaded, and gone (with its SUMO) within
    :data:`PARENT_CHECK_S` of its parent, however the parent ended (``kill -9`` included)."""
    single_threaded_worker()
    # tqdm's default lock is a multiprocessing semaphore, which a worker terminated by stop_workers would leave to
    # the resource tracker (a "leaked semaphore" warning at the end); one process needs only a thread lock.
    tqdm.set_lock(threading.RLock())

    def watch() -> None:
        while running(parent):
            time.sleep(PARENT_CHECK_S)
        os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def running(pid: int) -> bool:
    """Whether process ``pid`` runs (a killed parent that nobody reaped is a zombie: it has ended)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False
    except OSError:  # no /proc: ask the kernel whether the pid exists
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` fresh processes (forkserver: no SUMO or torch state inherited) set up by
    :func:`init_worker`."""
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("forkserver"),
        initializer=init_worker,
        initargs=(os.getpid(),),
    )


def stop_workers(pool: ProcessPoolExecutor) -> None:
    """End a pool's work now: pending tasks cancelled, running ones' processes (and their SUMO) terminated. (Python
    3.14's ``terminate_workers`` does this; 3.11 keeps the processes in ``_processes``.)"""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(5.0)
