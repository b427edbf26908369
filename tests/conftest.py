import os
import sys

import pytest
import torch

# tests import the shared catalogue as `problems`
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(autouse=True)
def _float64_default():
    before = torch.get_default_dtype()
    yield
    torch.set_default_dtype(before)
