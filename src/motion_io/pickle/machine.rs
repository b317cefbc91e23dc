//! The pickle machine: reads the opcodes (protocols 0–5, without out-of-band buffers) onto a
//! stack and a memo and builds the object tree. Calls are recorded, not run; every length is
//! checked against the bytes left, and memo copies are bounded, so damaged or hostile files fail
//! cleanly.

use super::Py;
use std::collections::HashMap;
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
#[error("byte {offset}: {msg}")]
pub struct PickleError {
    pub offset: usize,
    pub msg: String,
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn err<T>(&self, msg: impl Into<String>) -> Result<T, PickleError> {
        Err(PickleError {
            offset: self.pos,
            msg: msg.into(),
        })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], PickleError> {
        if n > self.data.len() - self.pos {
            return self.err(format!(
                "the pickle ends early (needs {n} more bytes, {} left)",
                self.data.len() - self.pos
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, PickleError> {
        Ok(self.take(1)?[0])
    }

    fn uint(&mut self, bytes: usize) -> Result<u64, PickleError> {
        let b = self.take(bytes)?;
        Ok(b.iter().rev().fold(0u64, |acc, &x| (acc << 8) | x as u64))
    }

    fn line(&mut self) -> Result<&'a str, PickleError> {
        let rest = &self.data[self.pos..];
        let Some(end) = rest.iter().position(|&b| b == b'\n') else {
            return self.err("the pickle ends inside a text line");
        };
        let s = std::str::from_utf8(&rest[..end]);
        self.pos += end + 1;
        match s {
            Ok(s) => Ok(s.trim_end_matches('\r')),
            Err(_) => self.err("a text line is not UTF-8"),
        }
    }
}

/// How deep values may nest. Data nests a few levels; a file of 100 000 nested lists would
/// overflow the stack of whatever walks (or drops) the tree, so it stops here.
pub const MAX_DEPTH: u16 = 100;

/// The machine's state: the bytes being read, the stack (each value with how deep it nests) and
/// the memo, and how much copying out of the memo is left before the file counts as hostile.
struct Machine<'a> {
    r: Reader<'a>,
    stack: Vec<(Py, u16)>,
    memo: HashMap<u64, (Py, u16)>,
    budget: usize,
    copied: usize,
}

/// Reads one pickle (protocols 0–5, without out-of-band buffers).
pub fn parse(data: &[u8]) -> Result<Py, PickleError> {
    let mut m = Machine {
        r: Reader { data, pos: 0 },
        stack: Vec::new(),
        memo: HashMap::new(),
        // memo entries are copies: bound the copying, so a small file cannot make a huge tree
        budget: 1_000_000 + 16 * data.len(),
        copied: 0,
    };
    while m.step()? {}
    match m.stack.pop() {
        Some((v, _)) if v != Py::Mark => Ok(v),
        _ => m.r.err("the pickle holds no value"),
    }
}

impl Machine<'_> {
    /// Runs one opcode; false at STOP.
    fn step(&mut self) -> Result<bool, PickleError> {
        let op = self.r.u8()?;
        match op {
            b'.' => return Ok(false),
            0x80 | 0x95 | b'(' | b'0' | b'1' | b'2' => self.control(op)?,
            b'N' | 0x88 | 0x89 | b'J' | b'K' | b'M' | 0x8a | 0x8b | b'I' | b'L' | b'G' | b'F' => {
                let v = self.number(op)?;
                self.push(v, 0)?
            }
            b'U' | b'T' | b'C' | b'B' | 0x8e | 0x96 | b'X' | 0x8c | 0x8d | b'S' => {
                let v = self.string(op)?;
                self.push(v, 0)?
            }
            b')'
            | b't'
            | 0x85..=0x87
            | b']'
            | b'l'
            | b'a'
            | b'e'
            | 0x90
            | 0x8f
            | 0x91
            | b'}'
            | b'd'
            | b's'
            | b'u' => self.container(op)?,
            b'c' | 0x93 | b'R' | 0x81 | 0x92 | b'b' | b'Q' | b'P' => self.object(op)?,
            b'p' | b'q' | b'r' | 0x94 | b'g' | b'h' | b'j' => self.memo(op)?,
            0x97 | 0x98 => {
                return self
                    .r
                    .err("out-of-band buffers (protocol 5) are not supported");
            }
            other => return self.r.err(format!("unknown opcode 0x{other:02x}")),
        }
        Ok(true)
    }

    /// Refuses a value that would nest `depth` levels deep, past [`MAX_DEPTH`].
    fn within_depth(&self, depth: u16) -> Result<(), PickleError> {
        if depth > MAX_DEPTH {
            return self.r.err(format!(
                "values nested more than {MAX_DEPTH} deep (the limit on nesting)"
            ));
        }
        Ok(())
    }

    /// Pushes `v`, which nests `depth` levels deep.
    fn push(&mut self, v: Py, depth: u16) -> Result<(), PickleError> {
        self.within_depth(depth)?;
        self.stack.push((v, depth));
        Ok(())
    }

    fn pop(&mut self) -> Result<(Py, u16), PickleError> {
        match self.stack.pop() {
            Some(v) => Ok(v),
            None => self.r.err("stack underflow"),
        }
    }

    /// The top of the stack, which now holds values nesting `inner` deep.
    fn top_holding(&mut self, inner: u16) -> Result<Option<&mut Py>, PickleError> {
        self.within_depth(inner + 1)?;
        Ok(self.stack.last_mut().map(|(v, d)| {
            *d = (*d).max(inner + 1);
            v
        }))
    }

    /// The items above the topmost mark, the mark removed, and how deep the deepest nests;
    /// `what` names the opcode for the error.
    fn pop_mark(&mut self, what: &str) -> Result<(Vec<Py>, u16), PickleError> {
        let Some(k) = self.stack.iter().rposition(|(v, _)| *v == Py::Mark) else {
            return self.r.err(format!("{what} without a mark"));
        };
        let items = self.stack.split_off(k + 1);
        self.stack.pop();
        Ok(unzip(items))
    }

    /// PROTO, FRAME, MARK, POP, POP_MARK, DUP.
    fn control(&mut self, op: u8) -> Result<(), PickleError> {
        match op {
            0x80 => {
                let v = self.r.u8()?;
                if v > 5 {
                    return self.r.err(format!("pickle protocol {v} is newer than 5"));
                }
            }
            0x95 => {
                self.r.uint(8)?; // FRAME: a length hint
            }
            b'(' => self.push(Py::Mark, 0)?,
            b'0' => {
                self.pop()?;
            }
            b'1' => {
                self.pop_mark("POP_MARK")?;
            }
            _ => {
                let (top, depth) = self.pop()?;
                self.stack.push((top.clone(), depth));
                self.stack.push((top, depth));
            }
        }
        Ok(())
    }

    /// None, booleans, integers and floats, binary and text.
    fn number(&mut self, op: u8) -> Result<Py, PickleError> {
        let r = &mut self.r;
        Ok(match op {
            b'N' => Py::None,
            0x88 => Py::Bool(true),
            0x89 => Py::Bool(false),
            b'J' => Py::Int(r.uint(4)? as u32 as i32 as i64),
            b'K' => Py::Int(r.uint(1)? as i64),
            b'M' => Py::Int(r.uint(2)? as i64),
            0x8a | 0x8b => {
                let n = if op == 0x8a { r.uint(1)? } else { r.uint(4)? } as usize;
                let b = r.take(n)?;
                if n > 8 {
                    return r.err(format!("an integer of {n} bytes"));
                }
                let mut v: i64 = 0;
                for (i, &x) in b.iter().enumerate() {
                    v |= (x as i64) << (8 * i);
                }
                if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                    v -= 1i64 << (8 * n); // two's complement of n bytes
                }
                Py::Int(v)
            }
            b'I' | b'L' => {
                let line = r.line()?;
                match line.trim_end_matches('L') {
                    "00" => Py::Bool(false),
                    "01" => Py::Bool(true),
                    t => match t.parse::<i64>() {
                        Ok(v) => Py::Int(v),
                        Err(_) => return r.err(format!("not an integer: {line:?}")),
                    },
                }
            }
            b'G' => Py::Float(f64::from_be_bytes(r.take(8)?.try_into().expect("8"))),
            _ => {
                let line = r.line()?;
                match line.parse::<f64>() {
                    Ok(v) => Py::Float(v),
                    Err(_) => return r.err(format!("not a float: {line:?}")),
                }
            }
        })
    }

    /// Byte strings (Python 2 `str`, which numpy stores its raw data as; `bytes`) and unicode.
    fn string(&mut self, op: u8) -> Result<Py, PickleError> {
        let r = &mut self.r;
        if op == b'S' {
            // protocol 0's STRING: a quoted Python literal on its own line
            let line = r.line()?;
            return match unquote(line) {
                Some(b) => Ok(Py::Bytes(b.into())),
                None => r.err(format!("STRING is not a quoted string: {line:?}")),
            };
        }
        let n = match op {
            b'U' | b'C' | 0x8c => r.uint(1)?,
            b'T' | b'B' | b'X' => r.uint(4)?,
            _ => r.uint(8)?,
        } as usize;
        let b = r.take(n)?;
        if matches!(op, b'X' | 0x8c | 0x8d) {
            match std::str::from_utf8(b) {
                Ok(s) => Ok(Py::Str(s.to_owned())),
                Err(_) => r.err("a unicode string is not UTF-8"),
            }
        } else {
            Ok(Py::Bytes(b.into()))
        }
    }

    /// Tuples, lists, sets (kept as lists) and dicts, built and added to.
    fn container(&mut self, op: u8) -> Result<(), PickleError> {
        let (made, inner) = match op {
            b')' => (Py::Tuple(Vec::new()), 0),
            b't' => {
                let (items, d) = self.pop_mark("TUPLE")?;
                (Py::Tuple(items), d)
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                if self.stack.len() < n {
                    return self.r.err("stack underflow");
                }
                let (items, d) = unzip(self.stack.split_off(self.stack.len() - n));
                (Py::Tuple(items), d)
            }
            b']' | 0x8f => (Py::List(Vec::new()), 0), // 0x8f: EMPTY_SET
            b'l' | 0x91 => {
                let (items, d) = self.pop_mark(if op == b'l' { "LIST" } else { "FROZENSET" })?;
                (Py::List(items), d)
            }
            b'}' => (Py::Dict(Vec::new()), 0),
            b'd' => {
                let (items, d) = self.pop_mark("DICT")?;
                (Py::Dict(pairs(items, &self.r)?), d)
            }
            b'a' | b'e' | 0x90 => {
                let (items, d, what) = if op == b'a' {
                    let (v, d) = self.pop()?;
                    (vec![v], d, "APPEND")
                } else {
                    let (items, d) = self.pop_mark("APPENDS")?;
                    (items, d, "APPENDS")
                };
                return match self.top_holding(d)? {
                    Some(Py::List(l)) => Ok(l.extend(items)),
                    _ => self.r.err(format!("{what} to something not a list")),
                };
            }
            _ => {
                let (items, d, what) = if op == b's' {
                    let (v, dv) = self.pop()?;
                    let (k, dk) = self.pop()?;
                    (vec![(k, v)], dv.max(dk), "SETITEM")
                } else {
                    let (items, d) = self.pop_mark("SETITEMS")?;
                    (pairs(items, &self.r)?, d, "SETITEMS")
                };
                return match self.top_holding(d)? {
                    Some(Py::Dict(dict)) => Ok(dict.extend(items)),
                    _ => self.r.err(format!("{what} on something not a dict")),
                };
            }
        };
        self.push(made, inner + 1)
    }

    /// Globals, calls and their BUILD state, persistent ids.
    fn object(&mut self, op: u8) -> Result<(), PickleError> {
        let (made, inner) = match op {
            b'c' => {
                let module = self.r.line()?.to_owned();
                let name = self.r.line()?.to_owned();
                return self.push(Py::Global { module, name }, 0);
            }
            0x93 => {
                let (name, _) = self.pop()?;
                let (module, _) = self.pop()?;
                match (module, name) {
                    (Py::Str(module), Py::Str(name)) => {
                        return self.push(Py::Global { module, name }, 0);
                    }
                    _ => return self.r.err("STACK_GLOBAL needs two strings"),
                }
            }
            b'R' | 0x81 | 0x92 => {
                if op == 0x92 {
                    self.pop()?; // NEWOBJ_EX's keyword arguments
                }
                let (args, da) = self.pop()?;
                let (callable, dc) = self.pop()?;
                (call(callable, args), da.max(dc))
            }
            b'b' => {
                let (state, d) = self.pop()?;
                return match self.top_holding(d)? {
                    Some(Py::Call { state: s, .. }) if s.is_none() => {
                        *s = Some(Box::new(state));
                        Ok(())
                    }
                    Some(Py::Dict(d)) => {
                        if let Py::Dict(more) = state {
                            d.extend(more)
                        }
                        Ok(())
                    }
                    Some(_) => Ok(()), // state for an object we do not interpret
                    None => self.r.err("BUILD on an empty stack"),
                };
            }
            b'Q' => {
                let (id, d) = self.pop()?;
                (Py::Persistent(Box::new(id)), d)
            }
            _ => (
                Py::Persistent(Box::new(Py::Str(self.r.line()?.to_owned()))),
                0,
            ),
        };
        self.push(made, inner + 1)
    }

    /// PUT and GET: memo entries are copies, and the copying is counted against the budget.
    fn memo(&mut self, op: u8) -> Result<(), PickleError> {
        let id = match op {
            b'p' | b'g' => match self.r.line()?.parse::<u64>() {
                Ok(v) => v,
                Err(_) if op == b'p' => return self.r.err("bad PUT index"),
                Err(_) => return self.r.err("bad GET index"),
            },
            b'q' | b'h' => self.r.uint(1)?,
            b'r' | b'j' => self.r.uint(4)?,
            _ => self.memo.len() as u64, // MEMOIZE
        };
        let put = matches!(op, b'p' | b'q' | b'r' | 0x94);
        let (value, depth) = match (put, self.stack.last(), self.memo.get(&id)) {
            (true, Some(top), _) => top,
            (true, None, _) => return self.r.err("PUT on an empty stack"),
            (false, _, Some(v)) => v,
            (false, _, None) => return self.r.err(format!("memo entry {id} was never stored")),
        };
        self.copied += value.nodes(self.budget - self.copied);
        if self.copied >= self.budget {
            return self
                .r
                .err("the pickle copies its objects too often to be data");
        }
        let value = (value.clone(), *depth);
        if put {
            self.memo.insert(id, value);
        } else {
            self.stack.push(value);
        }
        Ok(())
    }
}

/// The bytes of a Python 2 string literal (`'…'` or `"…"`, with backslash escapes).
fn unquote(line: &str) -> Option<Vec<u8>> {
    let q = line.chars().next().filter(|c| *c == '\'' || *c == '"')?;
    let body = line.strip_prefix(q)?.strip_suffix(q)?;
    let mut out = Vec::with_capacity(body.len());
    let mut chars = body.chars();
    while let Some(c) = chars.next() {
        if c != '\\' {
            out.extend_from_slice(c.encode_utf8(&mut [0; 4]).as_bytes());
            continue;
        }
        out.push(match chars.next()? {
            'n' => b'\n',
            't' => b'\t',
            'r' => b'\r',
            'x' => {
                let hex: String = chars.by_ref().take(2).collect();
                u8::from_str_radix(&hex, 16).ok()?
            }
            c @ ('\\' | '\'' | '"') => c as u8,
            _ => return None,
        });
    }
    Some(out)
}

/// Values and the deepest nesting among them.
fn unzip(items: Vec<(Py, u16)>) -> (Vec<Py>, u16) {
    let depth = items.iter().map(|(_, d)| *d).max().unwrap_or(0);
    (items.into_iter().map(|(v, _)| v).collect(), depth)
}

fn pairs(items: Vec<Py>, r: &Reader) -> Result<Vec<(Py, Py)>, PickleError> {
    if items.len() % 2 != 0 {
        return r.err("a dict with an odd number of items");
    }
    let mut it = items.into_iter();
    let mut out = Vec::new();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    Ok(out)
}

/// A call, evaluated where the result is plain data (bytes, an empty dict or list).
fn call(callable: Py, args: Py) -> Py {
    if let Py::Global { module, name } = &callable {
        match (module.as_str(), name.as_str(), &args) {
            // Python 3 writes `bytes` at protocol 2 as encode(latin-1 text)
            ("_codecs", "encode", Py::Tuple(a)) => {
                if let Some(Py::Str(s)) = a.first() {
                    return Py::Bytes(s.chars().map(|c| c as u32 as u8).collect::<Vec<_>>().into());
                }
            }
            ("collections", "OrderedDict", _) => return Py::Dict(Vec::new()),
            ("builtins" | "__builtin__", "set" | "frozenset" | "list", Py::Tuple(a)) => {
                return match a.first() {
                    Some(Py::List(l)) => Py::List(l.clone()),
                    _ => Py::List(Vec::new()),
                };
            }
            ("builtins" | "__builtin__", "bytes" | "bytearray", Py::Tuple(a)) if a.is_empty() => {
                return Py::Bytes(Arc::from(Vec::new()));
            }
            _ => {}
        }
    }
    Py::Call {
        callable: Box::new(callable),
        args: Box::new(args),
        state: None,
    }
}

impl Py {
    /// Nodes in this tree, counted up to `limit`.
    fn nodes(&self, limit: usize) -> usize {
        let mut n = 1;
        let mut add = |items: &mut dyn Iterator<Item = &Py>| {
            for v in items {
                if n >= limit {
                    break;
                }
                n += v.nodes(limit - n);
            }
        };
        match self {
            Py::Tuple(l) | Py::List(l) => add(&mut l.iter()),
            Py::Dict(d) => add(&mut d.iter().flat_map(|(k, v)| [k, v])),
            Py::Call {
                callable,
                args,
                state,
            } => add(&mut [callable.as_ref(), args.as_ref()]
                .into_iter()
                .chain(state.as_deref())),
            Py::Persistent(v) => add(&mut std::iter::once(v.as_ref())),
            _ => {}
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn protocol_0_strings_and_a_key_set_twice_read_as_python_reads_them() {
        let s = parse(b"S'a\\'b\\x41\\n'\n.").unwrap();
        assert_eq!(s, Py::Bytes(b"a'bA\n".to_vec().into()));
        assert!(parse(b"S'unquoted\n.").is_err());
        // {'k': 1, 'k': 2} as SETITEMS writes it: the last value holds
        let d = parse(b"\x80\x02}(U\x01kK\x01U\x01kK\x02u.").unwrap();
        assert_eq!(d.get("k"), Some(&Py::Int(2)));
        assert_eq!(d.keys(), ["k"]);
    }

    #[test]
    fn nesting_stops_at_its_limit() {
        let deep = |n: usize| {
            [
                b"\x80\x02".to_vec(),
                b"]".repeat(n),
                b"a".repeat(n - 1),
                b".".to_vec(),
            ]
            .concat()
        };
        assert!(parse(&deep(MAX_DEPTH as usize)).is_ok());
        let e = parse(&deep(MAX_DEPTH as usize + 2)).unwrap_err();
        assert!(e.msg.contains("the limit on nesting"), "{e}");
    }

    #[test]
    fn truncation_and_garbage_are_errors() {
        assert!(
            parse(b"\x80\x02}q\x00(X\x02\x00\x00")
                .unwrap_err()
                .msg
                .contains("ends early")
        );
        assert!(parse(b"\xff").unwrap_err().msg.contains("unknown opcode"));
        assert!(
            parse(b"\x80\x02h\x07.")
                .unwrap_err()
                .msg
                .contains("never stored")
        );
    }
}
