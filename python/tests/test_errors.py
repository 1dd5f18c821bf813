"""Bad input raises the named exceptions with the library's messages, never a crash."""

import numpy as np
import pytest

import binpick
from binpick.errors import Error, FileError, FormatError, InvalidInput
from conftest import FANDISK, FIX, FRAME


def test_hierarchy():
    assert issubclass(FileError, Error) and issubclass(FileError, OSError)
    assert issubclass(FormatError, Error) and issubclass(FormatError, ValueError)
    assert issubclass(InvalidInput, Error) and issubclass(InvalidInput, ValueError)
    assert binpick.Error is Error


def test_missing_file_is_a_file_error(tmp_path):
    with pytest.raises(FileError, match="nope.pcd") as e:
        binpick.read_cloud(tmp_path / "nope.pcd")
    assert e.value.errno == 2 and isinstance(e.value, OSError)
    with pytest.raises(FileError):
        binpick.Pipeline.from_cell(tmp_path / "nope.toml")
    with pytest.raises(FileError):
        binpick.Model.load(tmp_path / "nope.bpm")


def test_truncated_pcd_is_a_format_error(tmp_path):
    data = (FIX / "pcl" / "bun0.pcd").read_bytes()
    p = tmp_path / "cut.pcd"
    p.write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="cut.pcd"):
        binpick.read_cloud(p)


def test_garbage_model_and_cell_are_format_errors(tmp_path):
    (tmp_path / "bad.bpm").write_bytes(b"BPMODEL\0" + b"\x01" * 10)
    with pytest.raises(FormatError):
        binpick.Model.load(tmp_path / "bad.bpm")
    (tmp_path / "cell.toml").write_text("[bin\ninner_size = ")
    with pytest.raises(FormatError):
        binpick.Pipeline.from_cell(tmp_path / "cell.toml")


def test_unsupported_extension(tmp_path):
    with pytest.raises(FormatError, match="unsupported"):
        binpick.write_cloud(tmp_path / "c.xyz", np.zeros((3, 3), np.float32))
    with pytest.raises(InvalidInput, match="compressed"):
        binpick.write_cloud(tmp_path / "c.ply", np.zeros((3, 3), np.float32),
                            encoding="binary_compressed")


@pytest.mark.parametrize("leaf", [0.0, -1.0, float("nan"), float("inf")])
def test_absurd_leaf(leaf):
    with pytest.raises(InvalidInput, match="leaf"):
        binpick.voxel_grid(np.zeros((10, 3), np.float32), leaf=leaf)


def test_leaf_too_small_for_the_extent():
    pts = np.array([[0, 0, 0], [1e30, 1e30, 1e30]], np.float32)
    with pytest.raises(InvalidInput):
        binpick.voxel_grid(pts, leaf=1e-9)


def test_empty_and_all_nan_clouds():
    with pytest.raises(InvalidInput, match="no finite points"):
        binpick.statistical_outlier(np.full((5, 3), np.nan, np.float32))
    with pytest.raises(InvalidInput):
        binpick.estimate_normals(np.zeros((0, 3), np.float32))
    with pytest.raises(InvalidInput):
        binpick.register(model=np.zeros((0, 3), np.float32),
                         scene=binpick.read_cloud(FIX / "pcl" / "bun4.pcd"), voxel=0.01)


@pytest.mark.parametrize("shape", [(10,), (10, 2), (10, 4), (2, 2, 2)])
def test_wrong_shapes(shape):
    with pytest.raises(InvalidInput, match="shape"):
        binpick.Cloud(np.zeros(shape, np.float32))


def test_not_numbers():
    with pytest.raises(InvalidInput):
        binpick.voxel_grid([["a", "b", "c"]], leaf=0.1)
    with pytest.raises(TypeError):
        binpick.voxel_grid(np.zeros((3, 3), np.float32), leaf="big")


def test_normals_of_the_wrong_length():
    with pytest.raises(InvalidInput, match="rows"):
        binpick.Cloud(np.zeros((4, 3), np.float32), normals=np.zeros((3, 3), np.float32))


def test_bad_init_pose():
    c = binpick.read_cloud(FIX / "pcl" / "bun0.pcd")
    scaled = np.diag([2.0, 2.0, 2.0, 1.0])
    with pytest.raises(InvalidInput, match="rotation"):
        binpick.register(model=c, scene=c, voxel=0.01, init=scaled)
    with pytest.raises(InvalidInput, match="4, 4"):
        binpick.register(model=c, scene=c, voxel=0.01, init=np.eye(3))


def test_bad_names():
    c = np.zeros((3, 3), np.float32)
    with pytest.raises(InvalidInput, match="keypoints"):
        binpick.register(model=c, scene=c, voxel=0.01, keypoints="some")
    with pytest.raises(InvalidInput, match="kernel"):
        binpick.register(model=c, scene=c, voxel=0.01, kernel="cauchy:1")
    with pytest.raises(InvalidInput, match="axis"):
        binpick.passthrough(c, axis="w", min=0, max=1)
    with pytest.raises(InvalidInput, match="encoding"):
        binpick.write_cloud("x.pcd", c, encoding="zip")
    with pytest.raises(InvalidInput, match="iou_type"):
        binpick.coco_eval(FIX / "coco" / "gt.json", FIX / "coco" / "pred_good.json", iou_type="kp")
    with pytest.raises(InvalidInput, match="segmenter|depth"):
        binpick.Pipeline.from_cell(FANDISK / "cell.toml", segmenter="magic")


def test_frame_parts_that_do_not_fit():
    f = binpick.Frame.load(FRAME)
    with pytest.raises(InvalidInput, match="intensity image is"):
        binpick.Frame(intensity=np.zeros((5, 5)), cloud=f.cloud)
    with pytest.raises(InvalidInput, match="organized"):
        binpick.Frame(intensity=np.zeros((5, 5)), cloud=np.zeros((25, 3), np.float32))
    with pytest.raises(InvalidInput, match="grey"):
        binpick.Frame(intensity=np.zeros((5, 5, 3)), cloud=np.zeros((5, 5, 3), np.float32))
    with pytest.raises(InvalidInput, match="frame folder"):
        binpick.Pipeline.from_cell(FANDISK / "cell.toml").pick(42)


def test_polar_bad_mosaic():
    with pytest.raises(InvalidInput, match="even"):
        binpick.polar(np.zeros((5, 6), np.uint8))
    with pytest.raises(InvalidInput, match="either raw"):
        binpick.polar(np.zeros((4, 4)), i0=np.zeros((2, 2)))
