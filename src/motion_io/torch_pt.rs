//! `torch.save` archives (`.pt`): a zip holding a pickle (`<name>/data.pkl`) whose tensors point
//! at raw storages (`<name>/data/<key>`). The processed UIP-DB and GIP-DB splits ship this way.
//! Tensors are resolved into arrays; nothing in the pickle is run.

use super::pickle::{self, NdArray, Py};
use crate::motion_io::Malformed;
use std::collections::HashMap;

/// The archive's object with every tensor replaced by its values.
pub fn load(bytes: &[u8]) -> Result<Py, Malformed> {
    if bytes.starts_with(b"\x80\x02\x8a\x0a") {
        return Err(
            "a legacy (before PyTorch 1.6) archive: load and save it again with torch.save".into(),
        );
    }
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| format!("not a torch.save archive (zip): {e}"))?;
    let pkl = zip
        .file_names()
        .flatten()
        .find(|n| n.ends_with("/data.pkl") && n.matches('/').count() == 1)
        .map(|n| n.into_owned())
        .ok_or("not a torch.save archive: no <name>/data.pkl")?;
    let prefix = pkl.trim_end_matches("data.pkl").to_owned();
    let mut read = |name: &str| -> Result<Vec<u8>, Malformed> {
        let mut entry = zip.by_name(name).map_err(|e| format!("{name}: {e}"))?;
        // a compressed entry may inflate without bound: capped
        crate::bounded::read_zip_entry(&mut entry).map_err(|e| format!("{name}: {e}").into())
    };
    let root = pickle::parse(&read(&pkl)?).map_err(|e| format!("{pkl}: {e}"))?;
    let mut storages: HashMap<String, (Vec<u8>, &'static str)> = HashMap::new();
    resolve(root, &mut |key, class| {
        if !storages.contains_key(key) {
            let dtype = storage_dtype(class)?;
            storages.insert(
                key.to_owned(),
                (read(&format!("{prefix}data/{key}"))?, dtype),
            );
        }
        Ok(storages[key].clone())
    })
}

/// numpy-style type code of a typed storage class.
fn storage_dtype(class: &str) -> Result<&'static str, Malformed> {
    Ok(match class {
        "FloatStorage" => "f4",
        "DoubleStorage" => "f8",
        "LongStorage" => "i8",
        "IntStorage" => "i4",
        "ShortStorage" => "i2",
        "CharStorage" => "i1",
        "ByteStorage" | "BoolStorage" => "u1",
        other => return Err(format!("tensors of {other} are not supported").into()),
    })
}

type Storage = (Vec<u8>, &'static str);

fn resolve(
    v: Py,
    storage: &mut impl FnMut(&str, &str) -> Result<Storage, Malformed>,
) -> Result<Py, Malformed> {
    Ok(match v {
        Py::Call {
            callable,
            args,
            state,
        } => {
            if callable.global_name() == Some(("torch._utils", "_rebuild_tensor_v2")) {
                Py::Array(tensor(&args, storage)?)
            } else {
                Py::Call {
                    callable,
                    args: Box::new(resolve(*args, storage)?),
                    state: state
                        .map(|s| resolve(*s, storage).map(Box::new))
                        .transpose()?,
                }
            }
        }
        Py::List(l) => Py::List(
            l.into_iter()
                .map(|x| resolve(x, storage))
                .collect::<Result<_, _>>()?,
        ),
        Py::Tuple(l) => Py::Tuple(
            l.into_iter()
                .map(|x| resolve(x, storage))
                .collect::<Result<_, _>>()?,
        ),
        Py::Dict(d) => Py::Dict(
            d.into_iter()
                .map(|(k, x)| Ok((k, resolve(x, storage)?)))
                .collect::<Result<_, Malformed>>()?,
        ),
        other => other,
    })
}

/// `_rebuild_tensor_v2(storage, offset, size, stride, …)` read from its storage.
fn tensor(
    args: &Py,
    storage: &mut impl FnMut(&str, &str) -> Result<Storage, Malformed>,
) -> Result<NdArray, Malformed> {
    let Py::Tuple(a) = args else {
        return Err("a tensor without its arguments".into());
    };
    let (Some(Py::Persistent(id)), Some(offset), Some(Py::Tuple(size)), Some(Py::Tuple(stride))) =
        (a.first(), a.get(1).and_then(Py::int), a.get(2), a.get(3))
    else {
        return Err("a tensor's arguments are not (storage, offset, size, stride)".into());
    };
    let Py::Tuple(id) = id.as_ref() else {
        return Err("a tensor's storage reference is not a tuple".into());
    };
    let (Some(class), Some(key)) = (
        id.get(1).and_then(|c| c.global_name()),
        id.get(2).and_then(Py::text),
    ) else {
        return Err("a tensor's storage reference is not ('storage', class, key, …)".into());
    };
    let (raw, dtype) = storage(&key, class.1)?;
    let dims = |t: &[Py]| {
        t.iter()
            .map(|d| d.int().filter(|&v| v >= 0).map(|v| v as usize))
            .collect::<Option<Vec<usize>>>()
    };
    let (Some(shape), Some(stride)) = (dims(size), dims(stride)) else {
        return Err("a tensor's size or stride is not a tuple of sizes".into());
    };
    if shape.len() != stride.len() || offset < 0 {
        return Err("a tensor's size and stride differ in length".into());
    }
    let item: usize = dtype[1..].parse().expect("a size");
    let values = decode(&raw, dtype);
    // a tensor of a dataset reads each stored item at most once
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&c| c <= values.len())
        .ok_or_else(|| {
            format!(
                "a tensor of shape {shape:?} from storage {key}, which holds {} items",
                values.len()
            )
        })?;
    let mut data = Vec::with_capacity(count);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..count {
        let at = idx
            .iter()
            .zip(&stride)
            .try_fold(offset as usize, |a, (&i, &s)| {
                i.checked_mul(s)?.checked_add(a)
            });
        match at.and_then(|at| values.get(at)) {
            Some(&v) => data.push(v),
            None => {
                return Err(format!(
                    "storage {key} holds {} items of {item} bytes; the tensor reads past them",
                    values.len()
                )
                .into());
            }
        }
        // C order: the last axis runs fastest
        for k in (0..shape.len()).rev() {
            idx[k] += 1;
            if idx[k] < shape[k] {
                break;
            }
            idx[k] = 0;
        }
    }
    Ok(NdArray { shape, data })
}

/// Little-endian items of a storage as f64.
fn decode(raw: &[u8], dtype: &str) -> Vec<f64> {
    let size: usize = dtype[1..].parse().expect("a size");
    raw.chunks_exact(size)
        .map(|c| match dtype {
            "f4" => f32::from_le_bytes(c.try_into().expect("4")) as f64,
            "f8" => f64::from_le_bytes(c.try_into().expect("8")),
            "i8" => i64::from_le_bytes(c.try_into().expect("8")) as f64,
            "i4" => i32::from_le_bytes(c.try_into().expect("4")) as f64,
            "i2" => i16::from_le_bytes(c.try_into().expect("2")) as f64,
            "i1" => c[0] as i8 as f64,
            _ => c[0] as f64,
        })
        .collect()
}
