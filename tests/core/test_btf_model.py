import numpy as np
import pytest

from ttcore.btf import BTF, Directions, bonn81


def test_bonn81_rings():
    d = bonn81()
    assert len(d) == 81
    assert d.theta[0] == 0 and list(d.theta[1:7]) == [15] * 6
    assert list(d.phi[7:10]) == [0, 30, 60]
    assert d.theta[80] == 75 and d.phi[80] == pytest.approx(345)
    np.testing.assert_allclose(np.linalg.norm(d.vectors, axis=1), 1)


def test_nearest_and_mirror():
    d = bonn81()
    for i in (3, 20, 60, 80):
        assert d.nearest(d.vectors[i]) == i
        m = d.mirror(i)
        assert d.theta[m] == d.theta[i]
        assert (d.phi[m] - d.phi[i]) % 360 == pytest.approx(180)
    assert d.nearest(d.vectors[0]) == 0 and d.mirror(0) == 0
    idx, w = d.nearest_k(d.vectors[[5, 40]], k=3)
    assert idx[:, 0].tolist() == [5, 40]
    np.testing.assert_allclose(w.sum(1), 1)


def test_directions_validation():
    with pytest.raises(ValueError, match="theta"):
        Directions([95], [0])
    with pytest.raises(ValueError, match="differ"):
        Directions([0, 1], [0])
    assert Directions.from_dict(bonn81().to_dict()) == bonn81()
    assert Directions.from_vectors(bonn81().vectors) == bonn81()


def _btf(shape=(8, 6, 3, 81, 81)):
    data = np.arange(np.prod(shape), dtype=np.uint32).reshape(shape).astype(np.uint8)
    return BTF(data, bonn81(), bonn81(), name="t")


def test_btf_checks_shapes():
    with pytest.raises(ValueError, match="5 axes"):
        BTF(np.zeros((2, 2, 3), np.uint8), bonn81(), bonn81())
    with pytest.raises(ValueError, match="81 views"):
        BTF(np.zeros((2, 2, 3, 81, 80), np.uint8), bonn81(), bonn81())


def test_crop_is_a_view_and_follows_directions():
    b = _btf()
    c = b.crop(x=slice(2, 6), y=slice(0, 6), step=2, views=slice(0, 7))
    assert c.shape == (2, 3, 3, 7, 81)
    assert np.shares_memory(c.data, b.data)
    np.testing.assert_array_equal(c.data, b.data[2:6:2, 0:6:2, :, 0:7])
    assert c.views == bonn81().subset(range(7))
    sub = b.crop(lights=[80, 0])
    np.testing.assert_array_equal(sub.data, b.data[..., [80, 0]])
    assert sub.lights.theta.tolist() == [75, 0]
    assert len(sub.provenance["crops"]) == 1
    with pytest.raises(ValueError, match="selects nothing"):
        b.crop(x=slice(5, 5))


def test_image_is_rows_by_columns():
    b = _btf()
    img = b.image(3, 4)
    assert img.shape == (6, 8, 3)
    assert img[1, 2, 0] == b.data[2, 1, 0, 3, 4]
