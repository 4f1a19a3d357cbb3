"""The FLOP counter of ``benchmarks/bench_sb3.py --limit`` on a tiny known MLP."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import bench_sb3  # noqa: E402


def _net() -> torch.nn.Module:
    return torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(), torch.nn.Linear(4, 2))


def test_flops_of_a_tiny_mlp_are_counted_exactly():
    net, x = _net(), torch.zeros(5, 3)
    layers = bench_sb3.linear_layers(net, lambda: net(x), samples=5)
    assert layers == [("0", 1.0, 3, 4, False), ("2", 1.0, 4, 2, True)]
    # forward 2 * (3 * 4 + 4 * 2); backward: both weight gradients, the input
    # gradient of the second layer only (the first one's input needs none)
    assert bench_sb3.flops_per_sample(layers) == (40.0, 24.0 + 2 * 16.0)


def test_a_second_pass_in_the_same_batch_doubles_the_rows():
    net, x = _net(), torch.zeros(5, 3)
    layers = bench_sb3.linear_layers(net, lambda: net(torch.cat([x, -x])), samples=5)
    assert [layer[1] for layer in layers] == [2.0, 2.0]
    assert bench_sb3.flops_per_sample(layers) == (80.0, 112.0)
    assert len(net._forward_hooks) == 0 and len(net[0]._forward_hooks) == 0  # hooks removed


def test_minibatch_gemms_count_the_operations_of_their_shapes():
    layers = [("a", 2.0, 3, 4, False), ("b", 2.0, 4, 2, True)]
    gemms = bench_sb3.minibatch_gemms(layers, batch=5)
    assert [ops for _, ops in gemms] == [240.0, 240.0, 160.0, 160.0, 160.0]
    assert [tuple(call().shape) for call, _ in gemms] == [(10, 4), (4, 3), (10, 2), (2, 4),
                                                         (10, 4)]


def test_the_limit_table_has_a_row_per_thread_count_and_their_ratio(capsys):
    # 10 GFLOP in 1 s on one thread, 0.5 s on two; the GEMMs at 20 / 40, the square at 25 / 50
    bench_sb3._print_limit(10e9, {1: (1.0, 20e9, 25e9), 2: (0.5, 40e9, 50e9)})
    out = capsys.readouterr().out
    assert "| 1 | 1.000 | 10.0 | 20.0 | 50 % | 25.0 | 40 % |" in out
    assert "| 2 | 0.500 | 20.0 | 40.0 | 50 % | 50.0 | 40 % |" in out
    assert "the update on 2 threads / on 1: 0.50×" in out
