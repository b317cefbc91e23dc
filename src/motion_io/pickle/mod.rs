//! Python pickles as data, never as code: the research datasets (DIP-IMU, TotalCapture) ship as
//! pickled dicts of numpy arrays. No crate reads those: candle's reader lacks the string and bytes
//! opcodes numpy arrays are written with, and serde-pickle drops the arrays' dtype. This reader
//! builds the object tree (calls are recorded, not run) and interprets numpy's array
//! reconstruction. Every length is checked against the bytes left, so damaged files fail cleanly.

mod machine;
mod numpy;

use crate::motion_io::Malformed;
pub use machine::{PickleError, parse};
pub use numpy::NdArray;
use std::sync::Arc;

/// A pickled value. Calls (`REDUCE`, `NEWOBJ`) stay unevaluated, with their `BUILD` state.
#[derive(Clone, Debug, PartialEq)]
pub enum Py {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Arc<[u8]>),
    Tuple(Vec<Py>),
    List(Vec<Py>),
    Dict(Vec<(Py, Py)>),
    Global {
        module: String,
        name: String,
    },
    Call {
        callable: Box<Py>,
        args: Box<Py>,
        state: Option<Box<Py>>,
    },
    Persistent(Box<Py>),
    /// A tensor whose values were resolved from its archive (`torch_pt`).
    Array(NdArray),
    Mark,
}

impl Py {
    /// Text of a `str` (or a Python 2 byte string, read as Latin-1).
    pub fn text(&self) -> Option<String> {
        match self {
            Py::Str(s) => Some(s.clone()),
            Py::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
            _ => None,
        }
    }

    /// The value under a text key of a dict.
    pub fn get(&self, key: &str) -> Option<&Py> {
        match self {
            // a key set twice holds its last value, as in Python
            Py::Dict(d) => d
                .iter()
                .rev()
                .find(|(k, _)| k.text().as_deref() == Some(key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// The text keys of a dict.
    pub fn keys(&self) -> Vec<String> {
        match self {
            Py::Dict(d) => {
                let mut keys: Vec<String> = Vec::new();
                for k in d.iter().filter_map(|(k, _)| k.text()) {
                    if !keys.contains(&k) {
                        keys.push(k);
                    }
                }
                keys
            }
            _ => Vec::new(),
        }
    }

    pub fn int(&self) -> Option<i64> {
        match self {
            Py::Int(v) => Some(*v),
            Py::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }

    pub fn global_name(&self) -> Option<(&str, &str)> {
        match self {
            Py::Global { module, name } => Some((module, name)),
            _ => None,
        }
    }

    /// A numpy array (any numeric dtype) as f64 in C order, or a resolved tensor.
    pub fn ndarray(&self) -> Result<NdArray, Malformed> {
        numpy::ndarray(self)
    }

    /// What kind of value this is, for an error message.
    fn kind(&self) -> &'static str {
        match self {
            Py::None => "None",
            Py::Bool(_) => "a bool",
            Py::Int(_) => "an int",
            Py::Float(_) => "a float",
            Py::Str(_) | Py::Bytes(_) => "a string",
            Py::Tuple(_) => "a tuple",
            Py::List(_) => "a list",
            Py::Dict(_) => "a dict",
            Py::Global { .. } => "a class",
            Py::Call { .. } => "an object",
            Py::Persistent(_) => "a stored reference",
            Py::Array(_) => "an array",
            Py::Mark => "a mark",
        }
    }
}
