"""``python -m torch_effort``: the Hydra entry point (:func:`torch_effort.cli.main`)."""

from torch_effort.cli import main

if __name__ == "__main__":
    main()
