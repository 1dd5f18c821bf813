//! NumPy in and out.
//!
//! Out: [`view`] lends a Rust buffer to NumPy without copying, read-only, kept alive by the
//! Python object that owns it (the one `unsafe` block of the package). In: [`contiguous`] reads
//! a C-contiguous `float32` array in place and converts anything else (lists, `float64`,
//! strided views) once.

use binpick::cloud::Point;
use binpick::image::image::Image;
use nalgebra::Isometry3;
use numpy::ndarray::{ArrayViewD, IxDyn};
use numpy::{Element, PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::errors::{invalid, to_py};

/// [`view`] of an optional per-point attribute with `cols` values a point (1: a `(N,)` array).
pub(crate) fn optional_view<'py, T: Element>(
    owner: &Bound<'py, PyAny>,
    data: Option<&[T]>,
    cols: usize,
) -> PyResult<Option<Bound<'py, PyAny>>> {
    data.map(|d| {
        let n = d.len() / cols.max(1);
        let shape: &[usize] = if cols == 1 { &[n] } else { &[n, cols] };
        view(owner.clone(), d, shape)
    })
    .transpose()
}

/// A read-only NumPy array of `shape` over `data`, which `owner` owns.
///
/// `owner` must be a frozen (immutable) object whose buffer behind `data` is never moved or
/// reallocated while it lives: NumPy keeps `owner` as the array's base, so the buffer lives as
/// long as any view of it.
#[allow(unsafe_code)]
pub(crate) fn view<'py, T: Element>(
    owner: Bound<'py, PyAny>,
    data: &[T],
    shape: &[usize],
) -> PyResult<Bound<'py, PyAny>> {
    let py = owner.py();
    let a = ArrayViewD::from_shape(IxDyn(shape), data)
        .map_err(|e| invalid(format!("internal: a view of shape {shape:?}: {e}")))?;
    // SAFETY: `borrow_from_array` needs `data` to stay valid and unmoved until `owner` is
    // dropped. Every caller passes a slice of a `Vec` held by `owner`, a `#[pyclass(frozen)]`
    // that never mutates it; NumPy holds a reference to `owner` as the array's base.
    let arr = unsafe { PyArrayDyn::<T>::borrow_from_array(&a, owner) };
    let kw = PyDict::new(py);
    kw.set_item("write", false)?;
    arr.call_method("setflags", (), Some(&kw))?;
    Ok(arr.into_any())
}

/// `obj` as a C-contiguous NumPy array of `T`: itself when it already is one, a converted
/// copy otherwise (lists, other dtypes, strided views).
pub(crate) fn contiguous<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    what: &str,
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let py = obj.py();
    let np = py.import("numpy")?;
    let dtype = T::get_dtype(py);
    let kw = PyDict::new(py);
    kw.set_item("dtype", &dtype)?;
    let a = np
        .call_method("ascontiguousarray", (obj,), Some(&kw))
        .map_err(|e| invalid(format!("{what}: not convertible to a {dtype} array ({e})")))?;
    a.cast_into::<PyArrayDyn<T>>()
        .map_err(|e| invalid(format!("{what}: {e}")))
}

/// Points, and the `(width, height)` of an organized grid.
pub(crate) type PointsAndGrid = (Vec<Point>, Option<(usize, usize)>);

/// Points from an `(N, 3)` array, or an organized grid from an `(H, W, 3)` array (NaN where
/// nothing was measured): the points row by row and `Some((W, H))`.
pub(crate) fn points_from(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<PointsAndGrid> {
    let a = contiguous::<f32>(obj, what)?;
    let shape = a.shape().to_vec();
    let organized = match shape.as_slice() {
        [_, 3] => None,
        [h, w, 3] => Some((*w, *h)),
        _ => {
            return Err(invalid(format!(
                "{what}: an array of shape {shape:?}; points are (N, 3), an organized cloud (H, W, 3)"
            )));
        }
    };
    let ro = a.readonly();
    let flat = ro.as_slice().map_err(|e| invalid(format!("{what}: {e}")))?;
    let pts: &[Point] =
        bytemuck::try_cast_slice(flat).map_err(|e| invalid(format!("{what}: {e}")))?;
    Ok((pts.to_vec(), organized))
}

/// Unit vectors (normals) from an `(N, 3)` array of `n` rows.
pub(crate) fn vectors_from(
    obj: &Bound<'_, PyAny>,
    n: usize,
    what: &str,
) -> PyResult<Vec<nalgebra::Vector3<f32>>> {
    let (v, _) = points_from(obj, what)?;
    if v.len() != n {
        return Err(invalid(format!("{what}: {} rows for {n} points", v.len())));
    }
    Ok(v.into_iter().map(|p| p.coords).collect())
}

/// `n` values (curvature, intensity) from an `(N,)` array.
pub(crate) fn values_from(obj: &Bound<'_, PyAny>, n: usize, what: &str) -> PyResult<Vec<f32>> {
    let a = contiguous::<f32>(obj, what)?;
    if a.shape() != [n] {
        return Err(invalid(format!(
            "{what}: shape {:?} for {n} points; expected ({n},)",
            a.shape()
        )));
    }
    let ro = a.readonly();
    Ok(ro
        .as_slice()
        .map_err(|e| invalid(format!("{what}: {e}")))?
        .to_vec())
}

/// `n` RGB colours from an `(N, 3)` `uint8` array.
pub(crate) fn colors_from(obj: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<[u8; 3]>> {
    let a = contiguous::<u8>(obj, "colors")?;
    if a.shape() != [n, 3] {
        return Err(invalid(format!(
            "colors: shape {:?} for {n} points; expected ({n}, 3) uint8",
            a.shape()
        )));
    }
    let ro = a.readonly();
    let flat = ro.as_slice().map_err(|e| invalid(format!("colors: {e}")))?;
    Ok(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// A grey image from an `(H, W)` array of any real dtype (`uint8`, `uint16`, floats), values
/// kept as they are (0..255 for 8 bits, 0..65535 for 16).
pub(crate) fn image_from(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Image> {
    let a = contiguous::<f32>(obj, what)?;
    let shape = a.shape().to_vec();
    let [h, w] = shape.as_slice() else {
        return Err(invalid(format!(
            "{what}: an array of shape {shape:?}; images are (H, W) grey (convert colour first)"
        )));
    };
    let ro = a.readonly();
    let data = ro
        .as_slice()
        .map_err(|e| invalid(format!("{what}: {e}")))?
        .to_vec();
    Image::new(*w, *h, data).map_err(to_py)
}

/// An image as an `(H, W)` `float32` array (the buffer moves to NumPy, no copy).
pub(crate) fn image_to<'py>(py: Python<'py>, img: Image) -> PyResult<Bound<'py, PyAny>> {
    let (w, h) = (img.width, img.height);
    Ok(PyArray1::from_vec(py, img.data).reshape([h, w])?.into_any())
}

/// A pose as a `(4, 4)` `float64` array.
pub(crate) fn pose_to<'py>(py: Python<'py>, t: &Isometry3<f64>) -> PyResult<Bound<'py, PyAny>> {
    let rows = binpick::pose::se3::to_rows(t);
    let flat: Vec<f64> = rows.iter().flatten().copied().collect();
    Ok(PyArray1::from_vec(py, flat).reshape([4, 4])?.into_any())
}

/// A pose from a `(4, 4)` array (a rigid transform: orthonormal rotation, last row 0 0 0 1).
pub(crate) fn pose_from(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Isometry3<f64>> {
    let a = contiguous::<f64>(obj, what)?;
    if a.shape() != [4, 4] {
        return Err(invalid(format!(
            "{what}: shape {:?}; a pose is a (4, 4) matrix",
            a.shape()
        )));
    }
    let ro = a.readonly();
    let v = ro.as_slice().map_err(|e| invalid(format!("{what}: {e}")))?;
    let mut rows = [[0.0; 4]; 4];
    for (i, x) in v.iter().enumerate() {
        rows[i / 4][i % 4] = *x;
    }
    binpick::pose::se3::from_rows(&rows).map_err(|e| invalid(format!("{what}: {e}")))
}
