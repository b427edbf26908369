"""Lend a dataset's labels between its problems (torch_effort.datasets.exchange_labels).

Writes OUTPUT, the dataset SOURCE with every label replaced by the lowest converged solve from the
labels of its M nearest converged problems of the whole dataset (up to --rounds sweeps; a problem is
solved again only when a neighbour's label changed). Resumable: run the same command again after any
stop (SIGTERM or Ctrl-C stop it between shards; SIGKILL at any moment); the bytes are those of a run
that never stopped::

    OMP_NUM_THREADS=1 nice -n 10 python scripts/exchange_labels.py /work/data/gymnast \
        /work/data/gymnast_exchanged --m 4 --rounds 3

Train on the output as on any dataset (``--data`` of scripts/learning_curve.py, ``data=`` of
``python -m surrogate.train``).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import torch

from torch_effort.datasets.exchange import exchange_labels


def parse_args(argv=None) -> argparse.Namespace:
    """The command line (``argv``: default ``sys.argv[1:]``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", help="a dataset folder (python -m torch_effort.generate)")
    parser.add_argument("output", help="the folder to write (resumed when it holds the same exchange)")
    parser.add_argument("--m", type=int, default=4, help="neighbours per problem (default 4)")
    parser.add_argument("--rounds", type=int, default=2, help="sweeps at most (default 2)")
    parser.add_argument("--improvement", type=float, default=1e-9, help="relative fall that counts (default 1e-9)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(args.threads)
    logging.basicConfig(level=logging.INFO, format="[%(asctime)s][%(name)s][%(levelname)s] - %(message)s")
    stop = threading.Event()

    def handler(signum, frame):
        logging.getLogger(__name__).warning("signal %d: stopping after the solve in progress", signum)
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    state = exchange_labels(
        args.source, args.output, m=args.m, rounds=args.rounds, improvement=args.improvement, interrupt=stop
    )
    print(json.dumps({"complete": state["complete"], "rounds": state["rounds"]}, indent=1))
    return 0 if state["complete"] or not stop.is_set() else 130


if __name__ == "__main__":
    raise SystemExit(main())
