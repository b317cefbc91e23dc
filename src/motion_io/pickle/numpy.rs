//! numpy's array reconstruction read as data: `numpy.core.multiarray._reconstruct` with its
//! `(version, shape, dtype, order, data)` state becomes a C-order array of f64.

use super::Py;
use crate::motion_io::Malformed;

/// A numpy array (any numeric dtype) as f64 in C order, or a resolved tensor.
pub(super) fn ndarray(value: &Py) -> Result<NdArray, Malformed> {
    if let Py::Array(a) = value {
        return Ok(a.clone());
    }
    let Py::Call {
        callable,
        state: Some(state),
        ..
    } = value
    else {
        return Err(format!("not a numpy array ({})", value.kind()).into());
    };
    match callable.global_name() {
        Some((m, "_reconstruct")) if m.starts_with("numpy") => {}
        _ => return Err(format!("not a numpy array ({})", value.kind()).into()),
    }
    let Py::Tuple(st) = state.as_ref() else {
        return Err("numpy array without its state tuple".into());
    };
    let [_, Py::Tuple(shape), dtype, fortran, data] = st.as_slice() else {
        return Err("numpy array state is not (version, shape, dtype, order, data)".into());
    };
    let shape = shape
        .iter()
        .map(|d| d.int().filter(|&v| v >= 0).map(|v| v as usize))
        .collect::<Option<Vec<usize>>>()
        .ok_or("numpy array shape is not a tuple of sizes")?;
    let (kind, size, big_endian) = dtype_of(dtype)?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or("numpy array shape overflows")?;
    let Py::Bytes(raw) = data else {
        return Err("numpy array data is not raw bytes (object arrays are not supported)".into());
    };
    if raw.len() != count.saturating_mul(size) {
        return Err(format!(
            "numpy array of shape {shape:?} and {size}-byte items holds {} bytes, expected {}",
            raw.len(),
            count * size
        )
        .into());
    }
    let mut values: Vec<f64> = raw
        .chunks_exact(size)
        .map(|c| {
            let mut b = [0u8; 8];
            b[..size].copy_from_slice(c);
            if big_endian {
                b[..size].reverse();
            }
            match (kind, size) {
                ('f', 4) => f32::from_le_bytes(b[..4].try_into().expect("4")) as f64,
                ('f', 8) => f64::from_le_bytes(b),
                ('i', 1) => b[0] as i8 as f64,
                ('i', 2) => i16::from_le_bytes(b[..2].try_into().expect("2")) as f64,
                ('i', 4) => i32::from_le_bytes(b[..4].try_into().expect("4")) as f64,
                ('i', 8) => i64::from_le_bytes(b) as f64,
                ('u' | 'b', _) => u64::from_le_bytes(b) as f64,
                _ => f64::NAN,
            }
        })
        .collect();
    if fortran.int() == Some(1) && shape.len() > 1 {
        values = fortran_to_c(&values, &shape);
    }
    Ok(NdArray {
        shape,
        data: values,
    })
}

/// (kind, item size, big endian) of a pickled `numpy.dtype`.
fn dtype_of(d: &Py) -> Result<(char, usize, bool), Malformed> {
    let Py::Call {
        callable,
        args,
        state,
    } = d
    else {
        return Err("numpy array dtype is not a dtype".into());
    };
    if callable.global_name().map(|g| g.1) != Some("dtype") {
        return Err("numpy array dtype is not a dtype".into());
    }
    let code = match args.as_ref() {
        Py::Tuple(a) => a.first().and_then(Py::text),
        _ => None,
    }
    .ok_or("numpy dtype without its type code")?;
    let mut chars = code.chars();
    let kind = chars.next().unwrap_or('?');
    let size: usize = chars
        .as_str()
        .parse()
        .map_err(|_| format!("numpy dtype {code:?}"))?;
    let supported = matches!(
        (kind, size),
        ('f', 4 | 8) | ('i', 1 | 2 | 4 | 8) | ('u', 1 | 2 | 4 | 8) | ('b', 1)
    );
    if !supported {
        return Err(format!("numpy dtype {code:?} is not supported").into());
    }
    // the byte order is in the state; a dtype met again through the memo has none: native (<)
    let big = match state.as_deref() {
        Some(Py::Tuple(s)) => s.get(1).and_then(Py::text).as_deref() == Some(">"),
        _ => false,
    };
    Ok((kind, size, big))
}

fn fortran_to_c(values: &[f64], shape: &[usize]) -> Vec<f64> {
    let n = values.len();
    let mut out = vec![0.0; n];
    let mut idx = vec![0usize; shape.len()];
    for v in values {
        // `idx` walks Fortran order (first axis fastest); write at the C offset
        let c = idx.iter().zip(shape).fold(0, |acc, (&i, &d)| acc * d + i);
        out[c] = *v;
        for (i, &d) in idx.iter_mut().zip(shape) {
            *i += 1;
            if *i < d {
                break;
            }
            *i = 0;
        }
    }
    out
}

/// A numeric array in C order.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_becomes_c_order() {
        // [[1, 2, 3], [4, 5, 6]] stored column-major
        let f = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        assert_eq!(
            fortran_to_c(&f, &[2, 3]),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
    }
}
