//! A reader for the subset of Python's pickle protocol (0–5) that `torch.save` writes:
//! dicts/lists/tuples of strings, numbers and tensors, where tensors are rebuilt by
//! `torch._utils._rebuild_tensor_v2` from persistent storage ids. Arbitrary objects are
//! never executed: an unknown callable becomes an opaque [`Value::Object`].

use std::collections::HashMap;

/// A tensor as the pickle describes it: which storage, where in it, which shape/stride.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorRef {
    /// Key of the storage record (`data/<key>` in the archive).
    pub storage: String,
    /// Storage class name (e.g. `FloatStorage`) or dtype name.
    pub dtype: String,
    /// Offset into the storage, in elements.
    pub offset: usize,
    /// Shape.
    pub shape: Vec<usize>,
    /// Strides, in elements.
    pub stride: Vec<usize>,
}

/// A decoded pickle value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// `None`.
    None,
    /// A bool.
    Bool(bool),
    /// An int.
    Int(i64),
    /// A float.
    Float(f64),
    /// A str.
    Str(String),
    /// bytes.
    Bytes(Vec<u8>),
    /// A tuple.
    Tuple(Vec<Value>),
    /// A list.
    List(Vec<Value>),
    /// A dict, in insertion order.
    Dict(Vec<(Value, Value)>),
    /// A global reference `module.name`.
    Global(String),
    /// A storage reference from a persistent id: (dtype class, key).
    Storage(String, String),
    /// A tensor.
    Tensor(TensorRef),
    /// An object made by a callable we do not interpret.
    Object(String),
}

impl Value {
    fn as_usize_list(&self) -> Option<Vec<usize>> {
        match self {
            Value::Tuple(v) | Value::List(v) => v
                .iter()
                .map(|x| match x {
                    Value::Int(i) if *i >= 0 => Some(*i as usize),
                    _ => None,
                })
                .collect(),
            _ => None,
        }
    }
}

/// Parses a pickle stream. Errors are plain messages (the caller names the file).
pub fn parse(data: &[u8]) -> Result<Value, String> {
    let mut p = Parser {
        d: data,
        i: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
    };
    p.run()
}

struct Parser<'a> {
    d: &'a [u8],
    i: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
}

impl<'a> Parser<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if self.i + n > self.d.len() {
            return Err("pickle stream is truncated".into());
        }
        let s = &self.d[self.i..self.i + n];
        self.i += n;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()))
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()))
    }
    fn line(&mut self) -> Result<String, String> {
        let start = self.i;
        while self.i < self.d.len() && self.d[self.i] != b'\n' {
            self.i += 1;
        }
        if self.i >= self.d.len() {
            return Err("pickle stream is truncated".into());
        }
        let s = String::from_utf8_lossy(&self.d[start..self.i]).into_owned();
        self.i += 1;
        Ok(s)
    }
    fn pop(&mut self) -> Result<Value, String> {
        self.stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let m = self.marks.pop().ok_or("pickle MARK missing")?;
        if m > self.stack.len() {
            return Err("pickle MARK out of range".into());
        }
        Ok(self.stack.split_off(m))
    }
    fn top(&mut self) -> Result<&mut Value, String> {
        self.stack
            .last_mut()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn str_of(&mut self, n: usize) -> Result<Value, String> {
        let b = self.take(n)?;
        Ok(Value::Str(String::from_utf8_lossy(b).into_owned()))
    }

    fn run(&mut self) -> Result<Value, String> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => {
                    self.u8()?;
                }
                0x95 => {
                    self.u64()?;
                }
                b'.' => return self.pop(),
                b'(' => self.marks.push(self.stack.len()),
                b'}' => self.stack.push(Value::Dict(Vec::new())),
                b']' => self.stack.push(Value::List(Vec::new())),
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                0x8f => self.stack.push(Value::List(Vec::new())),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'K' => {
                    let v = self.u8()? as i64;
                    self.stack.push(Value::Int(v))
                }
                b'M' => {
                    let v = self.u16()? as i64;
                    self.stack.push(Value::Int(v))
                }
                b'J' => {
                    let v = self.u32()? as i32 as i64;
                    self.stack.push(Value::Int(v))
                }
                0x8a => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    if n > 8 {
                        return Err("pickle LONG1 wider than 64 bits".into());
                    }
                    let mut v: i64 = 0;
                    for (k, byte) in b.iter().enumerate() {
                        v |= (*byte as i64) << (8 * k);
                    }
                    if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                        v -= 1i64 << (8 * n);
                    }
                    self.stack.push(Value::Int(v))
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.stack
                        .push(Value::Float(f64::from_be_bytes(b.try_into().unwrap())))
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let v = self.str_of(n)?;
                    self.stack.push(v)
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let v = self.str_of(n)?;
                    self.stack.push(v)
                }
                0x8d => {
                    let n = self.u64()? as usize;
                    let v = self.str_of(n)?;
                    self.stack.push(v)
                }
                b'U' => {
                    let n = self.u8()? as usize;
                    let v = self.str_of(n)?;
                    self.stack.push(v)
                }
                b'T' => {
                    let n = self.u32()? as usize;
                    let v = self.str_of(n)?;
                    self.stack.push(v)
                }
                b'C' => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                b'B' => {
                    let n = self.u32()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                b'q' => {
                    let k = self.u8()? as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                b'r' => {
                    let k = self.u32()?;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                0x94 => {
                    let k = self.memo.len() as u32;
                    let v = self.top()?.clone();
                    self.memo.insert(k, v);
                }
                b'h' | b'j' => {
                    let k = if op == b'h' {
                        self.u8()? as u32
                    } else {
                        self.u32()?
                    };
                    let v = self
                        .memo
                        .get(&k)
                        .cloned()
                        .ok_or_else(|| format!("pickle memo {k} missing"))?;
                    self.stack.push(v)
                }
                b'c' => {
                    let m = self.line()?;
                    let n = self.line()?;
                    self.stack.push(Value::Global(format!("{m}.{n}")))
                }
                0x93 => {
                    let n = self.pop()?;
                    let m = self.pop()?;
                    match (m, n) {
                        (Value::Str(m), Value::Str(n)) => {
                            self.stack.push(Value::Global(format!("{m}.{n}")))
                        }
                        _ => return Err("pickle STACK_GLOBAL needs two strings".into()),
                    }
                }
                b't' => {
                    let v = self.pop_mark()?;
                    self.stack.push(Value::Tuple(v))
                }
                0x85 => {
                    let a = self.pop()?;
                    self.stack.push(Value::Tuple(vec![a]))
                }
                0x86 => {
                    let b = self.pop()?;
                    let a = self.pop()?;
                    self.stack.push(Value::Tuple(vec![a, b]))
                }
                0x87 => {
                    let c = self.pop()?;
                    let b = self.pop()?;
                    let a = self.pop()?;
                    self.stack.push(Value::Tuple(vec![a, b, c]))
                }
                b'l' => {
                    let v = self.pop_mark()?;
                    self.stack.push(Value::List(v))
                }
                b'd' => {
                    let v = self.pop_mark()?;
                    let mut d = Vec::new();
                    let mut it = v.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        d.push((k, v));
                    }
                    self.stack.push(Value::Dict(d))
                }
                b'0' => {
                    self.pop()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.stack.push(v)
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'a' => {
                    let v = self.pop()?;
                    match self.top()? {
                        Value::List(l) => l.push(v),
                        _ => return Err("pickle APPEND to a non-list".into()),
                    }
                }
                b'e' | 0x90 => {
                    let items = self.pop_mark()?;
                    match self.top()? {
                        Value::List(l) => l.extend(items),
                        _ => return Err("pickle APPENDS to a non-list".into()),
                    }
                }
                0x91 => {
                    let items = self.pop_mark()?;
                    self.stack.push(Value::List(items))
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    match self.top()? {
                        Value::Dict(d) => d.push((k, v)),
                        Value::Object(_) => {}
                        _ => return Err("pickle SETITEM on a non-dict".into()),
                    }
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    match self.top()? {
                        Value::Dict(d) => {
                            let mut it = items.into_iter();
                            while let (Some(k), Some(v)) = (it.next(), it.next()) {
                                d.push((k, v));
                            }
                        }
                        Value::Object(_) => {}
                        _ => return Err("pickle SETITEMS on a non-dict".into()),
                    }
                }
                b'b' => {
                    // BUILD sets attributes (e.g. a state dict's `_metadata`): not needed.
                    self.pop()?;
                }
                b'Q' => {
                    let pid = self.pop()?;
                    self.stack.push(persistent(pid)?)
                }
                b'R' => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    self.stack.push(reduce(f, args)?)
                }
                0x81 => {
                    let _args = self.pop()?;
                    let cls = self.pop()?;
                    let name = match cls {
                        Value::Global(g) => g,
                        _ => "object".into(),
                    };
                    self.stack.push(Value::Object(name))
                }
                other => {
                    return Err(format!(
                        "unsupported pickle opcode 0x{other:02x} at byte {}",
                        self.i - 1
                    ))
                }
            }
        }
    }
}

fn persistent(pid: Value) -> Result<Value, String> {
    match pid {
        Value::Tuple(v) if v.len() >= 3 && v[0] == Value::Str("storage".into()) => {
            let dtype = match &v[1] {
                Value::Global(g) => g.rsplit('.').next().unwrap_or("").to_string(),
                Value::Str(s) => s.clone(),
                _ => return Err("storage id without a type".into()),
            };
            let key = match &v[2] {
                Value::Str(s) => s.clone(),
                Value::Int(i) => i.to_string(),
                _ => return Err("storage id without a key".into()),
            };
            Ok(Value::Storage(dtype, key))
        }
        _ => Err("unsupported persistent id (not a torch storage)".into()),
    }
}

fn reduce(f: Value, args: Value) -> Result<Value, String> {
    let name = match &f {
        Value::Global(g) => g.as_str(),
        _ => return Ok(Value::Object("call".into())),
    };
    let a = match &args {
        Value::Tuple(v) => v.as_slice(),
        _ => &[],
    };
    match name {
        "torch._utils._rebuild_tensor_v2" | "torch._utils._rebuild_tensor" => {
            let (dtype, storage) = match a.first() {
                Some(Value::Storage(d, k)) => (d.clone(), k.clone()),
                _ => return Err(format!("{name} without a storage")),
            };
            let offset = match a.get(1) {
                Some(Value::Int(i)) if *i >= 0 => *i as usize,
                _ => return Err(format!("{name} without an offset")),
            };
            let shape = a
                .get(2)
                .and_then(Value::as_usize_list)
                .ok_or(format!("{name} without a shape"))?;
            let stride = a
                .get(3)
                .and_then(Value::as_usize_list)
                .ok_or(format!("{name} without strides"))?;
            if shape.len() != stride.len() {
                return Err(format!("{name}: shape and stride lengths differ"));
            }
            Ok(Value::Tensor(TensorRef {
                storage,
                dtype,
                offset,
                shape,
                stride,
            }))
        }
        "torch._utils._rebuild_parameter" | "torch._utils._rebuild_parameter_with_state" => a
            .first()
            .cloned()
            .ok_or_else(|| format!("{name} without a tensor")),
        "torch._tensor._rebuild_from_type_v2" => match (a.first(), a.get(2)) {
            (Some(inner), Some(inner_args)) => reduce(inner.clone(), inner_args.clone()),
            _ => Err(format!("{name} malformed")),
        },
        "collections.OrderedDict" | "builtins.dict" => Ok(Value::Dict(Vec::new())),
        _ => Ok(Value::Object(name.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_small_protocol2_dict() {
        // pickle.dumps({'a': 1, 'b': [1.5, 'x'], 'c': (True, None)}, protocol=2)
        let data: &[u8] = b"\x80\x02}q\x00(X\x01\x00\x00\x00aq\x01K\x01X\x01\x00\x00\x00bq\x02]q\x03(G?\xf8\x00\x00\x00\x00\x00\x00X\x01\x00\x00\x00xq\x04eX\x01\x00\x00\x00cq\x05\x88N\x86q\x06u.";
        let v = parse(data).unwrap();
        let Value::Dict(d) = v else { panic!() };
        assert_eq!(d[0], (Value::Str("a".into()), Value::Int(1)));
        assert_eq!(
            d[1].1,
            Value::List(vec![Value::Float(1.5), Value::Str("x".into())])
        );
        assert_eq!(d[2].1, Value::Tuple(vec![Value::Bool(true), Value::None]));
    }

    #[test]
    fn truncated_and_garbage_streams_are_errors() {
        assert!(parse(b"\x80\x02}q\x00(X\x01\x00").is_err());
        assert!(parse(b"\xff\xfe").is_err());
        assert!(parse(b"").is_err());
    }
}
