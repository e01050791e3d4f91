"""The scale-out tests run encoders at 1 torch thread, as a worker does; the thread count is
process-wide, so it is put back after each test for the tests that follow."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def keep_torch_threads():
    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)
