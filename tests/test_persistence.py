"""Saving and loading predictors and shields: data, not pickles; broken files fail clearly."""

from __future__ import annotations

import gc
import json
import warnings
import zipfile

import numpy as np
import pytest

from shieldkit import Shield, load_predictor, load_shield
from shieldkit.discretize import Boxes
from shieldkit.envs import CliffGrid, CliffWalkingModel, GridFeatures
from shieldkit.errors import NotFittedError, PersistenceError
from shieldkit.fallback import FixedAction, LeastRisky, RandomPermitted
from shieldkit.persistence import FORMAT_VERSION, read_archive, write_archive
from shieldkit.predictors import (
    LookupTablePredictor,
    MLPPredictor,
    OraclePredictor,
    SklearnPredictor,
)


def cliff_data(width=6, height=4, encoding="local"):
    grid = CliffGrid(width, height)
    cells, actions = np.nonzero(grid.available)
    return (GridFeatures(width, height, encoding).transform(cells), actions,
            grid.unsafe[cells, actions])


def _box_data():
    rng = np.random.default_rng(0)
    states = rng.uniform(-1.5, 1.5, size=(200, 2))
    actions = rng.integers(0, 3, size=200)
    unsafe = (states[:, 0] + 0.3 * actions) > 0.8
    return states, actions, unsafe


BACKENDS = {
    "mlp": (lambda: MLPPredictor(hidden=16, epochs=50), "local"),
    "table-index": (lambda: LookupTablePredictor(unknown=0.3), "index"),
    "table-boxes": (lambda: LookupTablePredictor(Boxes([-1, -1], [1, 1], [4, 3])), "boxes"),
    "oracle": (lambda: OraclePredictor(CliffWalkingModel(6, 4)), "index"),
}


def _fitted(name):
    make, encoding = BACKENDS[name]
    data = _box_data() if encoding == "boxes" else cliff_data(encoding=encoding)
    return make().fit(*data), data


@pytest.mark.parametrize("name", list(BACKENDS))
def test_predictor_round_trip_is_bit_identical(name, tmp_path):
    predictor, (states, actions, _) = _fitted(name)
    path = predictor.save(tmp_path / "p.npz")
    assert path == tmp_path / "p.npz"
    loaded = load_predictor(path)
    assert type(loaded) is type(predictor)
    assert repr(loaded) == repr(predictor)
    assert (loaded.n_features_in_, loaded.n_actions_) == (predictor.n_features_in_,
                                                          predictor.n_actions_)
    assert np.array_equal(loaded.predict_proba(states, actions),
                          predictor.predict_proba(states, actions))
    for state in np.unique(states, axis=0)[:50]:
        assert np.array_equal(loaded.risk(state), predictor.risk(state))
    if predictor.known_unsafe_ is not None:
        assert len(loaded.known_unsafe_) == len(predictor.known_unsafe_) > 0
    assert list(tmp_path.iterdir()) == [path]  # atomic: no temporary file left behind


def test_mlp_round_trip_keeps_weights_and_loss_curve(tmp_path):
    predictor, _ = _fitted("mlp")
    loaded = load_predictor(predictor.save(tmp_path / "m.npz"))
    for key, value in predictor.weights_.items():
        assert np.array_equal(loaded.weights_[key], value)
    assert loaded.loss_curve_ == predictor.loss_curve_
    assert loaded.get_params() == predictor.get_params()


def test_table_with_boxes_keeps_the_discretiser(tmp_path):
    predictor, _ = _fitted("table-boxes")
    loaded = load_predictor(predictor.save(tmp_path / "t.npz"))
    assert loaded.discretizer == predictor.discretizer
    assert loaded.unknown == predictor.unknown
    assert np.array_equal(loaded.counts_, predictor.counts_)


def test_no_pickle_inside(tmp_path):
    predictor, _ = _fitted("table-index")
    path = predictor.save(tmp_path / "p.npz")
    with np.load(path, allow_pickle=False) as archive:
        members = {name: archive[name] for name in archive.files}
    header = json.loads(members["__header__"].tobytes().decode())
    assert header["format"] == "shieldkit" and header["format_version"] == FORMAT_VERSION
    assert header["kind"] == "predictor"
    assert header["backend"] == "shieldkit.predictors.table:LookupTablePredictor"
    assert header["params"]["unknown"] == 0.3
    assert all(a.dtype != object for a in members.values())
    with zipfile.ZipFile(path) as zf:
        assert all(name.endswith(".npy") for name in zf.namelist())


def test_shield_round_trip(tmp_path):
    predictor, _ = _fitted("mlp")
    features = GridFeatures(12, 4, "local")
    for fallback in (RandomPermitted(5), FixedAction(2), LeastRisky(), "best"):
        shield = Shield(predictor, threshold=0.55, fallback=fallback, features=features)
        loaded = load_shield(shield.save(tmp_path / "s.npz"))
        assert loaded.threshold == 0.55
        assert type(loaded.fallback) is type(shield.fallback)
        assert loaded.fallback.to_config() == shield.fallback.to_config()
        assert loaded.features == features
        assert loaded.precompute is True
        for cell in range(48):
            assert np.array_equal(loaded.risk(cell), shield.risk(cell))
            for action in range(4):
                assert loaded.decide(cell, action).action == shield.decide(cell, action).action
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]
    shield = Shield(predictor, fallback=RandomPermitted(9), features=features,
                    precompute=False)
    assert load_shield(shield.save(tmp_path / "r.npz")).precompute is False


def test_random_fallback_sequence_survives_save_and_load(tmp_path):
    predictor, _ = _fitted("oracle")
    features = GridFeatures(6, 4, "index")
    original = Shield(predictor, fallback=RandomPermitted(9), features=features)
    loaded = load_shield(original.save(tmp_path / "r.npz"))
    start = CliffGrid(6, 4).start
    assert [loaded.decide(start, 1).action for _ in range(30)] == \
           [original.decide(start, 1).action for _ in range(30)]


def test_oracle_shield_round_trip(tmp_path):
    shield = Shield(OraclePredictor(CliffWalkingModel(12, 4, "stay")), threshold=0.0,
                    fallback="fixed:0", features=GridFeatures(12, 4, "index"))
    loaded = load_shield(shield.save(tmp_path / "o.npz"))
    assert loaded.predictor.model.grid.walls == "stay"
    for cell in range(48):
        assert np.array_equal(loaded.action_mask(cell), shield.action_mask(cell))


def test_load_shield_with_a_replacement_fallback(tmp_path):
    predictor, _ = _fitted("oracle")
    path = Shield(predictor, features=GridFeatures(6, 4, "index")).save(tmp_path / "s.npz")
    loaded = load_shield(path, fallback=lambda s, p, r, m: 3)
    assert loaded.decide(CliffGrid(6, 4).start, 1).action == 3


# --------------------------------------------------------------------------- refusals
def test_sklearn_predictor_cannot_be_saved(tmp_path):
    from sklearn.linear_model import LogisticRegression

    predictor = SklearnPredictor(LogisticRegression()).fit(*cliff_data())
    with pytest.raises(PersistenceError):
        predictor.save(tmp_path / "p.npz")
    with pytest.raises(PersistenceError):
        Shield(predictor).save(tmp_path / "s.npz")
    assert list(tmp_path.iterdir()) == []


def test_shield_with_a_user_fallback_cannot_be_saved(tmp_path):
    predictor, _ = _fitted("oracle")
    shield = Shield(predictor, fallback=lambda s, p, r, m: 0)
    with pytest.raises(PersistenceError, match="cannot be saved as data"):
        shield.save(tmp_path / "s.npz")
    assert list(tmp_path.iterdir()) == []


def test_table_with_a_lambda_discretiser_cannot_be_saved(tmp_path):
    predictor = LookupTablePredictor(discretizer=lambda s: 0).fit([[0.1]], [0], [0])
    with pytest.raises(PersistenceError, match=r"discretizer == .* cannot be saved as data"):
        predictor.save(tmp_path / "p.npz")
    assert list(tmp_path.iterdir()) == []


def test_unfitted_predictor_cannot_be_saved(tmp_path):
    with pytest.raises(NotFittedError):
        MLPPredictor().save(tmp_path / "p.npz")


def test_object_arrays_are_refused(tmp_path):
    with pytest.raises(PersistenceError, match="never pickles"):
        write_archive(tmp_path / "x.npz", {"kind": "predictor"},
                      {"a": np.array([{"x": 1}], dtype=object)})
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    predictor, _ = _fitted("table-index")
    path = predictor.save(tmp_path / "p.npz")
    before = path.read_bytes()

    def broken_savez(handle, **arrays):
        handle.write(b"PK partial")
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        predictor.save(path)
    assert path.read_bytes() == before
    assert list(tmp_path.iterdir()) == [path]


# --------------------------------------------------------------------------- broken files
def _saved(tmp_path):
    predictor, _ = _fitted("table-index")
    return predictor.save(tmp_path / "p.npz")


def test_missing_file(tmp_path):
    with pytest.raises(PersistenceError, match=r"path == '.*nope.npz': no such file "
                                               r"\(expected a file saved by EffectPredictor"):
        load_predictor(tmp_path / "nope.npz")
    with pytest.raises(PersistenceError, match=r"no such file .*Shield\.save"):
        load_shield(tmp_path / "nope.npz")


def test_a_directory_is_named_as_one(tmp_path):
    with pytest.raises(PersistenceError, match=r"path == '.*' is a directory, expected a "
                                               r"file saved by Shield\.save"):
        load_shield(tmp_path)
    with pytest.raises(PersistenceError, match="is a directory, expected a file saved by "
                                               r"EffectPredictor\.save"):
        load_predictor(tmp_path)


def _unclosed_files(loads, path):
    """ResourceWarnings (unclosed files) while each of ``loads`` fails on ``path`` and
    what it left is collected."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ResourceWarning)
        for load in loads:
            with pytest.raises(PersistenceError) as excinfo:
                load(path)
            del excinfo  # its traceback holds the frames that hold the handles
        gc.collect()
    return [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)]


@pytest.mark.parametrize("keep", [0, 1, 3, 30, 0.5, 0.9, -1])
def test_truncated_file(tmp_path, keep):
    path = _saved(tmp_path)
    raw = path.read_bytes()
    n = int(len(raw) * keep) if isinstance(keep, float) else keep % len(raw)
    path.write_bytes(raw[:n])
    with pytest.raises(PersistenceError, match="not a readable shieldkit file "
                                               r"\(truncated or corrupted\?\)"):
        load_predictor(path)
    assert _unclosed_files([load_predictor, load_shield], path) == []  # np.load's leaked


def test_corrupted_data_byte_is_detected(tmp_path):
    path = _saved(tmp_path)
    raw = bytearray(path.read_bytes())
    # a byte inside the stored "table" array: the member's CRC no longer matches
    offset = raw.index(b"table.npy") + 200
    raw[offset] ^= 0x01
    path.write_bytes(bytes(raw))
    with pytest.raises(PersistenceError, match="truncated or corrupted"):
        load_predictor(path)


def test_every_corrupted_byte_fails_cleanly_or_changes_nothing(tmp_path):
    """Flip every third byte in turn (all of them take 4 s; every byte was checked once
    while writing this test): loading raises PersistenceError (the zip's CRCs and
    structure, then the header checks) or, for bytes that only describe the archive
    (timestamps, attributes), loads the very same predictor. Never another exception
    (before the fix, 28 positions raised NotImplementedError from zipfile)."""
    predictor, (states, actions, _) = _fitted("table-index")
    path = predictor.save(tmp_path / "p.npz")
    reference = predictor.predict_proba(states, actions)
    raw = path.read_bytes()
    corrupt = tmp_path / "c.npz"
    failures = tried = 0
    for i in range(0, len(raw), 3):
        tried += 1
        data = bytearray(raw)
        data[i] ^= 0xFF
        corrupt.write_bytes(bytes(data))
        try:
            loaded = load_predictor(corrupt)
        except PersistenceError:
            failures += 1
            continue
        assert np.array_equal(loaded.predict_proba(states, actions), reference), i
    assert failures > 0.8 * tried


@pytest.mark.parametrize("version", [FORMAT_VERSION + 1, float(FORMAT_VERSION), True, "1"],
                         ids=repr)
def test_other_format_version(tmp_path, version):
    """Only the int 1 is version 1 (1.0 and True compared equal to it, and loaded)."""
    header, arrays = read_archive(_saved(tmp_path), kind="predictor")
    header = {k: v for k, v in header.items() if k != "arrays"}
    header["format_version"] = version
    path = write_archive(tmp_path / "v2.npz", header, arrays)
    with pytest.raises(PersistenceError, match=f"has format_version == {version!r}; "
                       f"this shieldkit reads version {FORMAT_VERSION}"):
        load_predictor(path)


def _rewrite(path, header, arrays):
    """Write an archive by hand (np.savez), bypassing write_archive's bookkeeping."""
    blob = np.frombuffer(json.dumps(header).encode(), np.uint8)
    with open(path, "wb") as handle:
        np.savez(handle, __header__=blob, **arrays)
    return path


def test_arrays_that_do_not_match_the_header(tmp_path):
    header, arrays = read_archive(_saved(tmp_path), kind="predictor")
    wrong_shape = dict(arrays, table=arrays["table"][:-1])
    with pytest.raises(PersistenceError, match=r"array 'table' has shape \(23, 4\) and dtype "
                       r"<f8, the header says \(24, 4\) and <f8"):
        load_predictor(_rewrite(tmp_path / "a.npz", header, wrong_shape))
    wrong_dtype = dict(arrays, table=arrays["table"].astype(np.float32))
    with pytest.raises(PersistenceError, match="array 'table' has shape"):
        load_predictor(_rewrite(tmp_path / "b.npz", header, wrong_dtype))
    missing = {k: v for k, v in arrays.items() if k != "counts"}
    with pytest.raises(PersistenceError, match="do not match the header's"):
        load_predictor(_rewrite(tmp_path / "c.npz", header, missing))


def test_header_that_does_not_match_the_backend(tmp_path):
    header, arrays = read_archive(_saved(tmp_path), kind="predictor")
    header = {k: v for k, v in header.items() if k != "arrays"}
    for change in ({"n_actions": 5}, {"n_features_in": 3}):
        path = write_archive(tmp_path / "h.npz", {**header, **change}, arrays)
        with pytest.raises(PersistenceError, match="cannot restore predictor"):
            load_predictor(path)
    mlp, _ = _fitted("mlp")
    mlp_header, mlp_arrays = mlp.to_header()
    path = write_archive(tmp_path / "m.npz", {"kind": "predictor", **mlp_header,
                                              "n_features_in": 3}, mlp_arrays)
    with pytest.raises(PersistenceError, match="cannot restore"):
        load_predictor(path)
    for broken in ({"backend": "builtins:dict"}, {"backend": "nowhere:Thing"},
                   {"params": {"bogus": 1}}, {"n_actions": "four"}):
        path = write_archive(tmp_path / "x.npz", {**header, **broken}, arrays)
        with pytest.raises(PersistenceError):
            load_predictor(path)
    path = write_archive(tmp_path / "y.npz", {k: v for k, v in header.items()
                                              if k != "backend"}, arrays)
    with pytest.raises(PersistenceError, match="cannot restore"):
        load_predictor(path)


def test_not_a_shieldkit_file(tmp_path):
    with pytest.raises(PersistenceError, match="has no shieldkit header"):
        load_predictor(_rewrite_plain(tmp_path / "plain.npz"))
    with pytest.raises(PersistenceError, match=r"is not a shieldkit file \(format == 'other'\)"):
        load_predictor(_rewrite(tmp_path / "o.npz", {"format": "other"}, {}))
    with pytest.raises(PersistenceError, match="corrupted header: a JSON list"):
        load_predictor(_rewrite(tmp_path / "l.npz", [1, 2], {}))
    blob = np.frombuffer(b"\xff{not json", np.uint8)
    np.savez(tmp_path / "j.npz", __header__=blob)
    with pytest.raises(PersistenceError, match="corrupted header"):
        load_predictor(tmp_path / "j.npz")
    np.save(tmp_path / "a.npy", np.zeros(3))
    with pytest.raises(PersistenceError, match=r"not an \.npz archive"):
        load_predictor(tmp_path / "a.npy")
    (tmp_path / "t.npz").write_text("hello")
    with pytest.raises(PersistenceError, match="not a readable shieldkit file"):
        load_predictor(tmp_path / "t.npz")


def _rewrite_plain(path):
    np.savez(path, x=np.zeros(2))
    return path


def test_kind_is_checked(tmp_path):
    predictor_path = _saved(tmp_path)
    with pytest.raises(PersistenceError, match="holds a 'predictor', expected a 'shield'"):
        load_shield(predictor_path)
    predictor, _ = _fitted("oracle")
    shield_path = Shield(predictor).save(tmp_path / "s.npz")
    with pytest.raises(PersistenceError, match="holds a 'shield', expected a 'predictor'"):
        load_predictor(shield_path)


def test_a_file_cannot_make_loading_import_a_foreign_module(tmp_path):
    """A header naming a module that is neither shieldkit's nor already imported is
    refused before anything is imported (loading never runs code a file names)."""
    import json as json_module
    import sys

    from shieldkit.persistence import read_archive, write_archive

    predictor, _ = _fitted("table-index")
    header, arrays = read_archive(predictor.save(tmp_path / "p.npz"), kind="predictor")
    header["backend"] = "antigravity:Backend"
    del header["format"], header["format_version"], header["arrays"]
    write_archive(tmp_path / "evil.npz", json_module.loads(json_module.dumps(header)), arrays)
    assert "antigravity" not in sys.modules
    with pytest.raises(PersistenceError, match="not shieldkit's"):
        load_predictor(tmp_path / "evil.npz")
    assert "antigravity" not in sys.modules


def test_a_file_that_is_no_archive_is_named_without_numpy_pickle_advice(tmp_path):
    path = tmp_path / "notes.npz"
    path.write_text("not a shield\n")
    with pytest.raises(PersistenceError, match=r"not an \.npz archive") as info:
        load_shield(path)
    assert "allow_pickle" not in str(info.value)


# --------------------------------------------------------------------------- components
def test_components_round_trip_as_data_and_keep_their_kind():
    """describe/rebuild (persistence's component descriptions): a fallback and a
    discretiser come back equal in behaviour, as JSON; a description read as the wrong
    kind of object is refused."""
    from shieldkit.fallback import Fallback
    from shieldkit.persistence import describe, rebuild

    boxes = Boxes([-1, -1], [1, 1], [4, 3])
    text = json.dumps(describe(boxes, what="discretiser"))
    again = rebuild(json.loads(text), base=Boxes, what="discretiser")
    points = np.array([[-0.9, 0.2], [0.5, 0.99], [2.0, -3.0]])
    np.testing.assert_array_equal(again.cells(points), boxes.cells(points))
    fixed = rebuild(json.loads(json.dumps(describe(FixedAction(2), what="fallback"))),
                    base=Fallback, what="fallback")
    assert isinstance(fixed, FixedAction) and fixed.to_config() == FixedAction(2).to_config()
    with pytest.raises(PersistenceError, match="is not a Fallback"):
        rebuild(describe(boxes, what="discretiser"), base=Fallback, what="fallback")
    with pytest.raises(PersistenceError, match=r"fallback == .*cannot be saved as data"):
        describe(lambda risk: 0, what="fallback")


def test_constructor_parameters_with_a_component_round_trip():
    from shieldkit.persistence import params_config, params_from_config

    table = LookupTablePredictor(Boxes([-1, -1], [1, 1], [4, 3]), unknown=0.25)
    config = params_config(table)
    assert config["unknown"] == 0.25 and "__component__" in config["discretizer"]
    params = params_from_config(json.loads(json.dumps(config)))
    rebuilt = LookupTablePredictor(**params)
    assert repr(rebuilt) == repr(table)


def test_the_private_config_module_forwards_to_persistence():
    """``shieldkit._config`` (0.1.0's home of describe/rebuild) re-exports the same
    functions, without a warning (a private module)."""
    from shieldkit import _config, persistence

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert _config.describe is persistence.describe
        assert _config.rebuild is persistence.rebuild
