"""Model file: exact round trip, clear ValueError on damage."""

from __future__ import annotations

import numpy as np
import pytest

from gss.learning.model_file import VERSION, load_model, save_model


def _content():
    rng = np.random.default_rng(0)
    arrays = {
        "values/joint_0/L1/means": rng.normal(size=(50, 5)),
        "values/joint_0/L1/prec_chol": rng.normal(size=(50, 5, 5)).astype(np.float32),
        "features/joint_0": np.array([3, 7, 11], dtype=np.int64),
        "mask": rng.random(10) > 0.5,
        "scalar": np.float64(np.pi),
        "special": np.array([np.nan, np.inf, -0.0, 5e-324]),
    }
    meta = {
        "features": {"joint_0": [3, 7, 11]},
        "gamma": 0.99004983,
        "horizon_s": 0.5,
        "n_bases": {"joint_0/L1": 50},
        "variable_names": ["a", "b"],
        "training": {"n": 10},
    }
    return arrays, meta


def test_round_trip_bit_exact(tmp_path):
    arrays, meta = _content()
    path = tmp_path / "m.npz"
    save_model(path, arrays, meta)
    got, got_meta = load_model(path)
    assert got_meta == meta
    assert set(got) == set(arrays)
    for k, a in arrays.items():
        a = np.asarray(a)
        assert got[k].dtype == a.dtype and got[k].shape == a.shape
        assert got[k].tobytes() == a.tobytes()


def test_bad_files(tmp_path):
    arrays, meta = _content()
    path = tmp_path / "m.npz"
    save_model(path, arrays, meta)
    raw = path.read_bytes()
    for i, data in enumerate([raw[: len(raw) // 2], raw[:10], b"", b"not a zip at all" * 20]):
        p = tmp_path / f"bad{i}.npz"
        p.write_bytes(data)
        with pytest.raises(ValueError):
            load_model(p)
    plain = tmp_path / "plain.npz"
    np.savez(plain, a=np.zeros(3))
    with pytest.raises(ValueError, match="not a gss-model"):
        load_model(plain)


def test_tampered_array_and_version(tmp_path):
    import json
    import zipfile

    arrays, meta = _content()
    path = tmp_path / "m.npz"
    save_model(path, arrays, meta)
    with np.load(path, allow_pickle=False) as z:
        content = {k: z[k] for k in z.files}
    header = json.loads(content["__header__"].tobytes())
    content["mask"] = ~content["mask"]
    np.savez(tmp_path / "t.npz", **content)
    with pytest.raises(ValueError, match="checksum"):
        load_model(tmp_path / "t.npz")
    header["version"] = VERSION + 1
    content["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v.npz", **content)
    with pytest.raises(ValueError, match="version"):
        load_model(tmp_path / "v.npz")
    assert zipfile.is_zipfile(path)


def test_rejects_object_arrays(tmp_path):
    with pytest.raises(ValueError):
        save_model(tmp_path / "o.npz", {"o": np.array(["x"], dtype=object)}, {})
