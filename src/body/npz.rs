//! Reading numeric arrays out of NumPy `.npz` archives (SMPL model files, AMASS motions).

use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    #[error("{file}: cannot open: {source}")]
    Open {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: not a readable .npz archive: {msg}")]
    Archive { file: PathBuf, msg: String },
    #[error("{file}: missing array '{name}'")]
    Missing { file: PathBuf, name: String },
    #[error("{file}: array '{name}': {msg}")]
    Array {
        file: PathBuf,
        name: String,
        msg: String,
    },
}

/// A numeric array as f64 in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

impl Array {
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

pub struct Npz<R: Read + Seek> {
    file: PathBuf,
    zip: zip::ZipArchive<R>,
}

impl Npz<std::io::BufReader<std::fs::File>> {
    pub fn open(path: &Path) -> Result<Self, NpzError> {
        let f = std::fs::File::open(path).map_err(|source| NpzError::Open {
            file: path.to_owned(),
            source,
        })?;
        Npz::from_reader(path, std::io::BufReader::new(f))
    }
}

impl<R: Read + Seek> Npz<R> {
    pub fn from_reader(path: &Path, reader: R) -> Result<Self, NpzError> {
        let zip = zip::ZipArchive::new(reader).map_err(|e| NpzError::Archive {
            file: path.to_owned(),
            msg: e.to_string(),
        })?;
        Ok(Npz {
            file: path.to_owned(),
            zip,
        })
    }

    pub fn has(&self, name: &str) -> bool {
        self.zip.index_for_name(&format!("{name}.npy")).is_some()
    }

    /// Reads array `name` (stored as `name.npy`), converting any float or integer dtype to f64.
    pub fn array(&mut self, name: &str) -> Result<Array, NpzError> {
        let err = |msg: String| NpzError::Array {
            file: self.file.clone(),
            name: name.to_owned(),
            msg,
        };
        let bytes = {
            let mut entry =
                self.zip
                    .by_name(&format!("{name}.npy"))
                    .map_err(|_| NpzError::Missing {
                        file: self.file.clone(),
                        name: name.to_owned(),
                    })?;
            crate::bounded::read_zip_entry(&mut entry).map_err(|e| err(e.to_string()))?
        };
        let npy = npyz::NpyFile::new(&bytes[..]).map_err(|e| err(e.to_string()))?;
        let shape: Vec<usize> = npy.shape().iter().map(|&d| d as usize).collect();
        // a header may claim any shape; the bytes that follow decide what can be read
        let claimed = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
        if claimed.is_none_or(|n| n > bytes.len()) {
            return Err(err(format!(
                "shape {shape:?} is larger than the {} bytes stored",
                bytes.len()
            )));
        }
        let fortran = npy.order() == npyz::Order::Fortran;
        let descr = npy.dtype().descr();
        // e.g. '<f8': byte order, kind, size
        let descr = descr.trim_matches('\'');
        let data: Vec<f64> = match descr.get(1..).unwrap_or("") {
            "f8" => npy.into_vec::<f64>().map_err(|e| err(e.to_string()))?,
            "f4" => to_f64(npy.into_vec::<f32>(), |v| v as f64, err)?,
            "i8" => to_f64(npy.into_vec::<i64>(), |v| v as f64, err)?,
            "i4" => to_f64(npy.into_vec::<i32>(), |v| v as f64, err)?,
            "u4" => to_f64(npy.into_vec::<u32>(), |v| v as f64, err)?,
            "u8" => to_f64(npy.into_vec::<u64>(), |v| v as f64, err)?,
            other => return Err(err(format!("unsupported dtype '{other}'"))),
        };
        let n: usize = shape.iter().product();
        if data.len() != n {
            return Err(err(format!("{} values for shape {shape:?}", data.len())));
        }
        if data.iter().any(|v| !v.is_finite()) {
            return Err(err("contains NaN or Inf".into()));
        }
        let data = if fortran {
            fortran_to_c(&shape, &data)
        } else {
            data
        };
        Ok(Array { shape, data })
    }
}

fn to_f64<T, E: std::fmt::Display>(
    v: Result<Vec<T>, E>,
    conv: fn(T) -> f64,
    err: impl Fn(String) -> NpzError,
) -> Result<Vec<f64>, NpzError> {
    v.map(|v| v.into_iter().map(conv).collect())
        .map_err(|e| err(e.to_string()))
}

fn fortran_to_c(shape: &[usize], data: &[f64]) -> Vec<f64> {
    let n = data.len();
    let mut out = vec![0.0; n];
    let mut idx = vec![0usize; shape.len()];
    for (c_pos, slot) in out.iter_mut().enumerate() {
        // decompose the C position into indices, then compose the Fortran position
        let mut rem = c_pos;
        for k in (0..shape.len()).rev() {
            idx[k] = rem % shape[k];
            rem /= shape[k];
        }
        let mut f_pos = 0;
        for k in (0..shape.len()).rev() {
            f_pos = f_pos * shape[k] + idx[k];
        }
        *slot = data[f_pos];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fortran_order_is_transposed() {
        // 2×3 matrix [[1,2,3],[4,5,6]] stored column-major
        let f = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        assert_eq!(
            fortran_to_c(&[2, 3], &f),
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
    }
}

/// One array to write into an `.npz`.
pub struct NpzArray<'a> {
    pub name: &'a str,
    pub shape: Vec<usize>,
    pub data: NpzData<'a>,
}

pub enum NpzData<'a> {
    F64(&'a [f64]),
    F32(&'a [f32]),
}

/// One array as `.npy` bytes.
fn npy_bytes<T: npyz::AutoSerialize + Copy>(
    name: &str,
    shape: &[u64],
    n: usize,
    data: &[T],
) -> std::io::Result<Vec<u8>> {
    use npyz::WriterBuilder;
    assert_eq!(data.len(), n, "{name}: data length matches shape");
    let mut bytes = Vec::new();
    let mut w = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(&mut bytes)
        .begin_nd()?;
    w.extend(data.iter().copied())?;
    w.finish()?;
    Ok(bytes)
}

/// Writes arrays as an uncompressed-per-entry `.npz` (deflate), readable by `numpy.load`; the
/// file appears whole or not at all ([`crate::staged`]).
pub fn write_npz(path: &Path, arrays: &[NpzArray]) -> Result<(), NpzError> {
    use std::io::Write;
    let err = |msg: String| NpzError::Archive {
        file: path.to_owned(),
        msg,
    };
    let open = |source| NpzError::Open {
        file: path.to_owned(),
        source,
    };
    let file = crate::staged::StagedFile::create(path).map_err(open)?;
    let mut zip = zip::ZipWriter::new(file);
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated);
    for a in arrays {
        let n: usize = a.shape.iter().product();
        let shape: Vec<u64> = a.shape.iter().map(|&d| d as u64).collect();
        let bytes = match a.data {
            NpzData::F64(d) => npy_bytes(&a.name, &shape, n, d),
            NpzData::F32(d) => npy_bytes(&a.name, &shape, n, d),
        }
        .map_err(|e| err(e.to_string()))?;
        zip.start_file(format!("{}.npy", a.name), opts)
            .map_err(|e| err(e.to_string()))?;
        zip.write_all(&bytes).map_err(|e| err(e.to_string()))?;
    }
    let file = zip.finish().map_err(|e| err(e.to_string()))?;
    file.commit().map_err(open)
}
