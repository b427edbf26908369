"""The README's cart-pole example runs and converges (documentation is code)."""

import os
import re

import torch


def test_readme_cart_pole_example_runs():
    path = os.path.join(os.path.dirname(__file__), "..", "README.md")
    with open(path) as handle:
        text = handle.read()
    block = re.search(r"<!-- README-EXAMPLE-START -->\n```python\n(.*?)```", text, re.S).group(1)
    assert len(block.strip().splitlines()) <= 25
    scope: dict = {}
    exec(compile(block, "README.md", "exec"), scope)
    solution = scope["solution"]
    assert bool(solution.converged.all())
    motion = scope["motion"]
    assert motion["position"].shape == (4, 41, 2)
    # the motion ends where it was asked to
    torch.testing.assert_close(motion["position"][:, -1, 1], torch.tensor([0.1, 0.2, 0.3, 0.4], dtype=torch.float64))
    # efforts grow with the distance the cart must travel
    assert bool((solution.effort.diff() > 0).all())
