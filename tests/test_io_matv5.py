"""The defensive MAT level-5 reader agrees with scipy on what scipy writes, and refuses
malformed or non-data content with InputError."""

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.io.matv5 import MatStruct, loadmat_v5


@pytest.mark.parametrize("compress", [False, True])
def test_agrees_with_scipy(tmp_path, compress):
    import scipy.io

    st = np.zeros((1, 2), dtype=[("NAME", object), ("SIG", object)])
    st[0, 0] = ("a", np.arange(6.0).reshape(3, 2))
    st[0, 1] = ("bé", np.ones((2, 3), np.float32))
    cell = np.empty((1, 2), dtype=object)
    cell[0, 0], cell[0, 1] = "x", np.int16([1, -2, 3])
    data = {"dbl": np.arange(12.0).reshape(3, 4), "i32": np.int32([[1, -5]]),
            "u8": np.uint8([250]), "flag": np.array([[True, False]]), "cplx": np.array([1 + 2j]),
            "txt": "hello", "rows": np.array(["ab", "cd"]), "st": st, "cell": cell}
    p = tmp_path / "t.mat"
    scipy.io.savemat(str(p), data, do_compression=compress)
    m = loadmat_v5(p)
    np.testing.assert_array_equal(m["dbl"], data["dbl"])
    assert m["i32"].dtype == np.int32 and m["i32"].tolist() == [[1, -5]]
    assert m["u8"].tolist() == [[250]] and m["flag"].dtype == bool
    assert m["cplx"].ravel()[0] == 1 + 2j
    assert m["txt"].tolist() == ["hello"] and m["rows"].tolist() == ["ab", "cd"]
    e = m["st"].ravel()
    assert isinstance(e[0], MatStruct) and list(e[0]) == ["NAME", "SIG"]
    assert e[1]["NAME"].tolist() == ["bé"]
    np.testing.assert_array_equal(e[0]["SIG"], np.arange(6.0).reshape(3, 2))
    assert m["cell"].shape == (1, 2) and m["cell"][0, 1].tolist() == [[1, -2, 3]]


def test_refuses_bad_and_code(tmp_path):
    p = tmp_path / "b.mat"
    p.write_bytes(b"\x89HDF\r\n" + bytes(600))
    with pytest.raises(InputError, match="v7.3"):
        loadmat_v5(p)
    head = b"MATLAB 5.0 MAT-file".ljust(124, b" ") + b"\x00\x01IM"
    # a miMATRIX that claims more bytes than the file holds
    p.write_bytes(head + np.uint32([14, 1 << 30]).tobytes())
    with pytest.raises(InputError, match="bytes of element data"):
        loadmat_v5(p)
    # a function-handle class (16): refused, never evaluated
    flags = np.uint32([6, 8]).tobytes() + np.uint32([16, 0]).tobytes()
    dims = np.uint32([5, 8]).tobytes() + np.int32([1, 1]).tobytes()
    name = np.uint32([1, 1]).tobytes() + b"f" + bytes(7)
    body = flags + dims + name
    p.write_bytes(head + np.uint32([14, len(body)]).tobytes() + body)
    with pytest.raises(InputError, match="function handle"):
        loadmat_v5(p)
    # dimensions far beyond the data: refused before allocating
    dims = np.uint32([5, 8]).tobytes() + np.int32([100000, 100000]).tobytes()
    flags = np.uint32([6, 8]).tobytes() + np.uint32([6, 0]).tobytes()
    body = flags + dims + name + np.uint32([9, 8]).tobytes() + bytes(8)
    p.write_bytes(head + np.uint32([14, len(body)]).tobytes() + body)
    with pytest.raises(InputError, match="dimensions"):
        loadmat_v5(p)
