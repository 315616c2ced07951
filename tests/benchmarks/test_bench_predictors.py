"""Predictor cost per backend: one state (all 4 actions) and batches of (state, action) rows.

Baselines, measured in the same run: a dict lookup (cell -> 4 permitted flags) and a
numpy table lookup (row of a (48, 4) array, or a fancy-indexed gather for a batch). The
same 4-190-1 MLP run by torch eager is the reference for the numpy fast path. The BLAS
group measures the multithreaded-BLAS trap on small matrices: the textbook one-matmul
numpy forward pass with 1 and 2 BLAS threads, beside the library's own pass.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from threadpoolctl import ThreadpoolController, threadpool_info

from tests.benchmarks.constants import (
    BACKENDS,
    BATCH_SIZES,
    BLAS_GROUP,
    EDGE_CELL,
    EDGE_GROUP,
    RISK_GROUP,
    SAFE_CELL,
    measure,
)
from tests.benchmarks.constants import batch_group as _batch_group


def _torch_input(backend, cells) -> torch.Tensor:
    """Raw input of ``torch_module()``: state features followed by the one-hot action."""
    cells = np.atleast_1d(cells)
    states = backend.features.transform(np.repeat(cells, 4))
    return torch.as_tensor(np.hstack([states, np.tile(np.eye(4), (len(cells), 1))]))


# ---------------------------------------------------------------- one state, 4 actions
def test_baseline_dict_lookup(benchmark, gate_dict):
    measure(benchmark, RISK_GROUP, lambda: gate_dict[SAFE_CELL], baseline=True)


def test_baseline_numpy_table_lookup(benchmark, grid):
    table = grid.unsafe.astype(np.float64)
    measure(benchmark, RISK_GROUP, lambda: table[SAFE_CELL])


@pytest.mark.parametrize("name", BACKENDS)
def test_risk(benchmark, backends, name):
    backend = backends[name]
    state = backend.state(SAFE_CELL)
    risk = measure(benchmark, RISK_GROUP, lambda: backend.predictor.risk(state))
    assert risk.shape == (4,)


@pytest.mark.parametrize("name", BACKENDS)
def test_risk_unchecked(benchmark, backends, name):
    backend = backends[name]
    state = backend.state(SAFE_CELL)
    risk = measure(benchmark, RISK_GROUP, lambda: backend.predictor.risk_unchecked(state))
    assert np.allclose(risk, backend.predictor.risk(state))


@pytest.mark.parametrize("name", ["mlp-local", "mlp-absolute"])
def test_torch_eager_4_actions(benchmark, backends, name):
    """The same network in torch eager, the reference for the "4x faster" target."""
    backend = backends[name]
    module = backend.predictor.torch_module()
    x = _torch_input(backend, SAFE_CELL)

    def run():
        with torch.no_grad():
            return module(x)

    out = measure(benchmark, RISK_GROUP, run)
    assert np.allclose(out.numpy()[:, 0], backend.predictor.risk(backend.state(SAFE_CELL)),
                       atol=1e-6)


def test_baseline_dict_lookup_edge(benchmark, gate_dict):
    measure(benchmark, EDGE_GROUP, lambda: gate_dict[EDGE_CELL], baseline=True)


@pytest.mark.parametrize("name", ["mlp-local", "mlp-absolute", "sklearn-logreg"])
@pytest.mark.parametrize("checked", [True, False], ids=["risk", "risk_unchecked"])
def test_risk_known_unsafe(benchmark, backends, name, checked):
    """A state of the training data with an unsafe action: the forced-1.0 path."""
    backend = backends[name]
    predictor = backend.predictor
    # The 12x4 edge cell has the local features of a 6x4 edge cell; with the absolute
    # encoding take the 6x4 grid's edge cell (row 2, col 1) instead.
    state = (backend.state(EDGE_CELL) if name != "mlp-absolute"
             else np.array([2.0, 1.0]))
    fn = predictor.risk if checked else predictor.risk_unchecked
    risk = measure(benchmark, EDGE_GROUP, lambda: fn(state))
    assert risk[2] == 1.0  # "down" is known unsafe


# ---------------------------------------------------------------- batches
@pytest.mark.parametrize("n", BATCH_SIZES)
def test_baseline_numpy_table_gather(benchmark, grid, batch_cells, n):
    table = grid.unsafe.astype(np.float64)
    cells, actions = batch_cells[n]
    measure(benchmark, _batch_group(n), lambda: table[cells, actions], baseline=True, rows=n)


@pytest.mark.parametrize("n", BATCH_SIZES)
def test_baseline_dict_lookup_rows(benchmark, gate_dict, batch_cells, n):
    cells, actions = batch_cells[n]
    pairs = list(zip(cells.tolist(), actions.tolist(), strict=True))
    measure(benchmark, _batch_group(n), lambda: [gate_dict[c][a] for c, a in pairs], rows=n)


@pytest.mark.parametrize("n", BATCH_SIZES)
@pytest.mark.parametrize("name", BACKENDS)
def test_predict_proba(benchmark, backends, batch_cells, name, n):
    backend = backends[name]
    cells, actions = batch_cells[n]
    states = backend.features.transform(cells)
    proba = measure(benchmark, _batch_group(n),
                    lambda: backend.predictor.predict_proba(states, actions), rows=n)
    assert proba.shape == (n,)


@pytest.mark.parametrize("n", BATCH_SIZES)
def test_predict_proba_unchecked_mlp(benchmark, backends, batch_cells, n):
    """Without input/output validation: the validation's share of the checked call."""
    backend = backends["mlp-local"]
    cells, actions = batch_cells[n]
    states = backend.features.transform(cells)
    proba = measure(benchmark, _batch_group(n),
                    lambda: backend.predictor.predict_proba_unchecked(states, actions), rows=n)
    assert np.array_equal(proba, backend.predictor.predict_proba(states, actions))


@pytest.mark.parametrize("n", [1024, 65_536])
def test_torch_eager_rows(benchmark, backends, batch_cells, n):
    backend = backends["mlp-local"]
    cells, actions = batch_cells[n]
    states = backend.features.transform(cells)
    x = torch.as_tensor(np.hstack([states, np.eye(4)[actions]]))
    module = backend.predictor.torch_module()

    def run():
        with torch.no_grad():
            return module(x)

    measure(benchmark, _batch_group(n), run, rows=n)


# ---------------------------------------------------------------- the BLAS thread trap
def _textbook_forward(predictor):
    """The obvious float32 numpy pass: one (n, d + 4) x (d + 4, 190) matmul."""
    w = predictor.weights_
    w_state = w["w_state"] / predictor.scale_
    w1 = np.hstack([w_state, w["w_action"]]).T.astype(np.float32)
    b1 = (w["b_hidden"] - w_state @ predictor.mean_).astype(np.float32)
    w2 = w["w_out"].astype(np.float32)
    b2 = np.float32(w["b_out"][0])
    eye = np.eye(4, dtype=np.float32)

    def forward(states, actions):
        x = np.hstack([states.astype(np.float32), eye[actions]])
        hidden = 1.0 / (1.0 + np.exp(-(x @ w1 + b1)))
        return 1.0 / (1.0 + np.exp(-(hidden @ w2 + b2)))

    return forward


_controller = None


def _blas_limit(threads: int):
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=threads, user_api="blas")


@pytest.mark.parametrize("threads", [1, 2])
def test_blas_threads_textbook_numpy(benchmark, backends, batch_cells, threads):
    backend = backends["mlp-local"]
    cells, actions = batch_cells[1024]
    states = backend.features.transform(cells)
    forward = _textbook_forward(backend.predictor)
    with _blas_limit(threads):
        proba = measure(benchmark, BLAS_GROUP, lambda: forward(states, actions),
                        baseline=threads == 1, rows=1024, blas_threads=threads)
    # the model alone: the library also forces known-unsafe pairs to 1.0, this pass not
    model = ~backend.predictor.known_unsafe_.contains(states, actions)
    assert model.any()
    assert np.allclose(proba[model], backend.predictor.predict_proba(states, actions)[model],
                       atol=1e-5)


@pytest.mark.parametrize("threads", [1, 2])
def test_blas_threads_shieldkit(benchmark, backends, batch_cells, threads):
    """The library's pass with the caller's BLAS set to 1 or 2 threads: it must not care."""
    backend = backends["mlp-local"]
    cells, actions = batch_cells[1024]
    states = backend.features.transform(cells)
    with _blas_limit(threads):
        measure(benchmark, BLAS_GROUP,
                lambda: backend.predictor.predict_proba(states, actions),
                rows=1024, blas_threads=threads)


@pytest.mark.parametrize("threads", [1, 2])
def test_blas_threads_torch_eager(benchmark, backends, batch_cells, threads):
    backend = backends["mlp-local"]
    cells, actions = batch_cells[1024]
    x = torch.as_tensor(np.hstack([backend.features.transform(cells), np.eye(4)[actions]]))
    module = backend.predictor.torch_module()

    def run():
        with torch.no_grad():
            return module(x)

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        measure(benchmark, BLAS_GROUP, run, rows=1024, torch_threads=threads)
    finally:
        torch.set_num_threads(previous)


def test_library_keeps_global_thread_settings(backends, batch_cells):
    """Predicting (small and large batches) and fitting leave BLAS and torch threads as
    the user set them."""
    def settings():
        return ([(i["user_api"], i["internal_api"], i["num_threads"])
                 for i in threadpool_info()], torch.get_num_threads())

    before = settings()
    backend = backends["mlp-local"]
    for n in BATCH_SIZES:
        cells, actions = batch_cells[n]
        backend.predictor.predict_proba(backend.features.transform(cells), actions)
    backend.predictor.risk(backend.state(SAFE_CELL))
    assert settings() == before
    states = backend.features.transform(np.arange(8))
    type(backend.predictor)(hidden=8, epochs=2).fit(states, np.arange(8) % 4, np.arange(8) < 2)
    assert settings() == before
