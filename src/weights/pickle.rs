//! A reader for the subset of Python's pickle protocol (0–5) that `torch.save` writes for a
//! state dict: dicts/lists/tuples of strings, numbers and tensors, where tensors are rebuilt
//! by `torch._utils._rebuild_tensor_v2` from persistent storage ids. Like PyTorch's
//! `torch.load(weights_only=True)`, nothing is ever executed and only an allow-list of
//! globals is accepted ([`ALLOWED_GLOBALS`], plus the `torch.*Storage` classes).
//!
//! # Threat model
//!
//! A checkpoint is untrusted input: a few bytes written by anyone. The reader promises to
//! return a value or an error — never to panic, run code, overflow the stack or use memory
//! out of proportion to the file — against each class of hostile pickle:
//!
//! 1. **Code execution**: `GLOBAL`/`STACK_GLOBAL` naming anything outside the allow-list
//!    (`os.system`, `builtins.eval`, `subprocess.Popen`, …) is refused on the spot, naming
//!    the global — wherever it is in the file, even under a key the engine would ignore.
//!    `INST`, `OBJ`, `EXT*` and every other opcode not listed are refused.
//! 2. **Recursion**: containers nest at most [`MAX_DEPTH`] deep (checked as they are
//!    built; depths are tracked beside the stack, so the parser itself never recurses, and
//!    dropping or walking a value recurses at most that deep).
//! 3. **Memory amplification**: the stack, the mark stack and the memo have size caps
//!    ([`MAX_STACK`], [`MAX_MEMO`]), and every value created or copied (`DUP`, `GET`, `PUT`
//!    copy: values are not shared) is charged against a budget of decoded bytes
//!    proportional to the stream's length ([`decoded_budget`]), so an 84-byte
//!    `DUP`/`APPEND` loop or a `PUT`/`GET` doubling chain stops at a few MiB.
//! 4. **Unchecked arithmetic**: every length read from the stream is checked against what is
//!    left of it before use (`BINUNICODE8` of 2⁶⁴−1 bytes is "truncated", not a wrap-around);
//!    shapes have at most [`MAX_DIMS`] dimensions. Shape products, strides and offsets are
//!    checked by the tensor reader (`pth`), before any allocation.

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

/// Deepest nesting of containers accepted (a state dict is about 4 deep).
pub const MAX_DEPTH: u32 = 64;
/// Most values on the stack at once.
pub const MAX_STACK: usize = 1 << 20;
/// Most open `MARK`s and memo entries.
pub const MAX_MEMO: usize = 1 << 20;
/// Most dimensions of a tensor.
pub const MAX_DIMS: usize = 16;
/// Longest global name (`module.name`).
const MAX_GLOBAL_LEN: usize = 256;

/// The globals a state dict needs, as PyTorch's `weights_only=True` unpickler accepts them;
/// besides these only `torch.<Type>Storage` classes of a known element type are accepted.
pub const ALLOWED_GLOBALS: &[&str] = &[
    "collections.OrderedDict",
    "torch._utils._rebuild_tensor",
    "torch._utils._rebuild_tensor_v2",
    "torch._utils._rebuild_parameter",
    "torch._utils._rebuild_parameter_with_state",
    "torch._tensor._rebuild_from_type_v2",
    "torch.nn.parameter.Parameter",
    "torch.Tensor",
    "torch.device",
];

/// Storage classes accepted after `torch.`.
const STORAGE_CLASSES: &[&str] = &[
    "FloatStorage",
    "HalfStorage",
    "BFloat16Storage",
    "DoubleStorage",
    "LongStorage",
    "IntStorage",
    "ShortStorage",
    "CharStorage",
    "ByteStorage",
    "BoolStorage",
];

fn allowed(global: &str) -> bool {
    ALLOWED_GLOBALS.contains(&global)
        || global
            .strip_prefix("torch.")
            .is_some_and(|c| STORAGE_CLASSES.contains(&c))
}

/// How many decoded bytes (values as held in memory, counted with
/// `size_of::<Value>()` per value plus their text) a stream of `len` bytes may create:
/// 64 per stream byte plus 16 MiB. A real torch.save pickle creates about 10 per byte.
pub fn decoded_budget(len: usize) -> u64 {
    (len as u64).saturating_mul(64).saturating_add(16 << 20)
}

/// Parses a pickle stream. Errors are plain messages (the caller names the file).
pub fn parse(data: &[u8]) -> Result<Value, String> {
    let mut p = Parser {
        d: data,
        i: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        budget: decoded_budget(data.len()),
    };
    p.run()
}

/// A stack entry: the value, how deep its containers nest (0 for a scalar), and what it
/// weighs in decoded bytes (with everything it contains).
#[derive(Clone)]
struct Node {
    v: Value,
    depth: u32,
    weight: u64,
}

const NODE: u64 = std::mem::size_of::<Value>() as u64;

fn leaf(v: Value) -> Node {
    let text = match &v {
        Value::Str(s) | Value::Global(s) | Value::Object(s) => s.len() as u64,
        Value::Bytes(b) => b.len() as u64,
        _ => 0,
    };
    Node {
        v,
        depth: 0,
        weight: NODE + text,
    }
}

struct Parser<'a> {
    d: &'a [u8],
    i: usize,
    stack: Vec<Node>,
    marks: Vec<usize>,
    memo: HashMap<u32, Node>,
    budget: u64,
}

impl<'a> Parser<'a> {
    fn take(&mut self, n: u64) -> Result<&'a [u8], String> {
        let left = (self.d.len() - self.i) as u64;
        if n > left {
            return Err(format!(
                "pickle stream is truncated (an opcode at byte {} wants {n} bytes, {left} are left)",
                self.i
            ));
        }
        let s = &self.d[self.i..self.i + n as usize];
        self.i += n as usize;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Result<u64, String> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }
    fn line(&mut self) -> Result<String, String> {
        let rest = &self.d[self.i..];
        let n = rest
            .iter()
            .take(MAX_GLOBAL_LEN + 1)
            .position(|&b| b == b'\n')
            .ok_or("pickle GLOBAL line is truncated or too long")?;
        let s = String::from_utf8_lossy(&rest[..n]).into_owned();
        self.i += n + 1;
        Ok(s)
    }
    /// Takes `w` decoded bytes from the budget.
    fn charge(&mut self, w: u64) -> Result<(), String> {
        if w > self.budget {
            return Err(format!(
                "pickle decodes to more than {} for a {}-byte stream (memory amplification?): refused",
                crate::io::fmt_bytes(decoded_budget(self.d.len())),
                self.d.len()
            ));
        }
        self.budget -= w;
        Ok(())
    }
    /// Pushes a node whose weight has already been charged.
    fn push_node(&mut self, n: Node) -> Result<(), String> {
        if self.stack.len() >= MAX_STACK {
            return Err(format!(
                "pickle stack holds more than {MAX_STACK} values: refused"
            ));
        }
        self.stack.push(n);
        Ok(())
    }
    /// Pushes a new scalar, charging it.
    fn push(&mut self, v: Value) -> Result<(), String> {
        let n = leaf(v);
        self.charge(n.weight)?;
        self.push_node(n)
    }
    /// Pushes a new container made of `items` (already charged), charging the container.
    fn push_container(
        &mut self,
        items: Vec<Node>,
        make: fn(Vec<Value>) -> Value,
    ) -> Result<(), String> {
        let n = container(items, make)?;
        self.charge(NODE)?;
        self.push_node(n)
    }
    fn pop(&mut self) -> Result<Node, String> {
        self.stack
            .pop()
            .ok_or_else(|| format!("pickle stack underflow at byte {}", self.i))
    }
    fn pop_mark(&mut self) -> Result<Vec<Node>, String> {
        let m = self.marks.pop().ok_or("pickle MARK missing")?;
        if m > self.stack.len() {
            return Err("pickle MARK out of range".into());
        }
        Ok(self.stack.split_off(m))
    }
    fn top(&mut self) -> Result<&mut Node, String> {
        let i = self.i;
        self.stack
            .last_mut()
            .ok_or_else(|| format!("pickle stack underflow at byte {i}"))
    }
    /// A copy of the top of the stack (DUP, PUT), charged in full: values are not shared.
    fn copy_top(&mut self) -> Result<Node, String> {
        let n = self.top()?.clone();
        self.charge(n.weight)?;
        Ok(n)
    }
    fn str_of(&mut self, n: u64) -> Result<(), String> {
        let b = self.take(n)?;
        self.push(Value::Str(String::from_utf8_lossy(b).into_owned()))
    }
    fn bytes_of(&mut self, n: u64) -> Result<(), String> {
        let b = self.take(n)?.to_vec();
        self.push(Value::Bytes(b))
    }
    fn memo_put(&mut self, k: u32) -> Result<(), String> {
        if self.memo.len() >= MAX_MEMO && !self.memo.contains_key(&k) {
            return Err(format!(
                "pickle memo holds more than {MAX_MEMO} values: refused"
            ));
        }
        let n = self.copy_top()?;
        self.memo.insert(k, n);
        Ok(())
    }
    fn global(&mut self, name: String) -> Result<(), String> {
        if !allowed(&name) {
            return Err(format!(
                "pickle refers to global {}, which a state dict does not need: refused (only tensors, storages, OrderedDict and plain data are accepted, as with torch.load(weights_only=True))",
                crate::error::quote(&name)
            ));
        }
        self.push(Value::Global(name))
    }
    /// Adds `items` (key, value pairs) to the dict on top of the stack.
    fn set_items(&mut self, items: Vec<Node>) -> Result<(), String> {
        if !items.len().is_multiple_of(2) {
            return Err("pickle SETITEMS with an odd number of items".into());
        }
        let top = self.top()?;
        let deepest = items.iter().map(|n| n.depth).max().unwrap_or(0);
        let weight: u64 = items.iter().map(|n| n.weight).sum();
        match &mut top.v {
            Value::Dict(d) => {
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    d.push((k.v, v.v));
                }
            }
            Value::Object(_) => return Ok(()),
            _ => return Err("pickle SETITEM(S) on a non-dict".into()),
        }
        top.depth = top.depth.max(deepest + 1);
        top.weight += weight;
        check_depth(top.depth)
    }
    /// Adds `items` to the list on top of the stack.
    fn append(&mut self, items: Vec<Node>) -> Result<(), String> {
        let top = self.top()?;
        let deepest = items.iter().map(|n| n.depth).max().unwrap_or(0);
        let weight: u64 = items.iter().map(|n| n.weight).sum();
        match &mut top.v {
            Value::List(l) => l.extend(items.into_iter().map(|n| n.v)),
            _ => return Err("pickle APPEND(S) to a non-list".into()),
        }
        top.depth = top.depth.max(deepest + 1);
        top.weight += weight;
        check_depth(top.depth)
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
                b'.' => return Ok(self.pop()?.v),
                b'(' => {
                    if self.marks.len() >= MAX_MEMO {
                        return Err(format!("pickle has more than {MAX_MEMO} open MARKs: refused"));
                    }
                    self.marks.push(self.stack.len())
                }
                b'}' => self.push_container(Vec::new(), |_| Value::Dict(Vec::new()))?,
                b']' => self.push_container(Vec::new(), Value::List)?,
                b')' => self.push_container(Vec::new(), Value::Tuple)?,
                b'N' => self.push(Value::None)?,
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'K' => {
                    let v = self.u8()? as i64;
                    self.push(Value::Int(v))?
                }
                b'M' => {
                    let v = self.u16()? as i64;
                    self.push(Value::Int(v))?
                }
                b'J' => {
                    let v = self.u32()? as i32 as i64;
                    self.push(Value::Int(v))?
                }
                0x8a => {
                    let n = self.u8()? as usize;
                    if n > 8 {
                        return Err("pickle LONG1 wider than 64 bits".into());
                    }
                    let b = self.take(n as u64)?;
                    let mut v: i64 = 0;
                    for (k, byte) in b.iter().enumerate() {
                        v |= (*byte as i64) << (8 * k);
                    }
                    if n > 0 && n < 8 && b[n - 1] & 0x80 != 0 {
                        v -= 1i64 << (8 * n);
                    }
                    self.push(Value::Int(v))?
                }
                b'G' => {
                    let mut a = [0u8; 8];
                    a.copy_from_slice(self.take(8)?);
                    self.push(Value::Float(f64::from_be_bytes(a)))?
                }
                b'X' | b'T' => {
                    let n = self.u32()? as u64;
                    self.str_of(n)?
                }
                0x8c | b'U' => {
                    let n = self.u8()? as u64;
                    self.str_of(n)?
                }
                0x8d => {
                    let n = self.u64()?;
                    self.str_of(n)?
                }
                b'C' => {
                    let n = self.u8()? as u64;
                    self.bytes_of(n)?
                }
                b'B' => {
                    let n = self.u32()? as u64;
                    self.bytes_of(n)?
                }
                0x8e => {
                    let n = self.u64()?;
                    self.bytes_of(n)?
                }
                b'q' => {
                    let k = self.u8()? as u32;
                    self.memo_put(k)?
                }
                b'r' => {
                    let k = self.u32()?;
                    self.memo_put(k)?
                }
                0x94 => {
                    let k = u32::try_from(self.memo.len()).map_err(|_| "pickle memo is full")?;
                    self.memo_put(k)?
                }
                b'h' | b'j' => {
                    let k = if op == b'h' {
                        self.u8()? as u32
                    } else {
                        self.u32()?
                    };
                    let n = self
                        .memo
                        .get(&k)
                        .cloned()
                        .ok_or_else(|| format!("pickle memo {k} missing"))?;
                    self.charge(n.weight)?;
                    self.push_node(n)?
                }
                b'c' => {
                    let m = self.line()?;
                    let n = self.line()?;
                    self.global(format!("{m}.{n}"))?
                }
                0x93 => {
                    let n = self.pop()?;
                    let m = self.pop()?;
                    match (m.v, n.v) {
                        (Value::Str(m), Value::Str(n)) if m.len() + n.len() < MAX_GLOBAL_LEN => {
                            self.global(format!("{m}.{n}"))?
                        }
                        _ => return Err("pickle STACK_GLOBAL needs two short strings".into()),
                    }
                }
                b't' => {
                    let v = self.pop_mark()?;
                    self.push_container(v, Value::Tuple)?
                }
                0x85 => {
                    let a = self.pop()?;
                    self.push_container(vec![a], Value::Tuple)?
                }
                0x86 => {
                    let b = self.pop()?;
                    let a = self.pop()?;
                    self.push_container(vec![a, b], Value::Tuple)?
                }
                0x87 => {
                    let c = self.pop()?;
                    let b = self.pop()?;
                    let a = self.pop()?;
                    self.push_container(vec![a, b, c], Value::Tuple)?
                }
                b'l' => {
                    let v = self.pop_mark()?;
                    self.push_container(v, Value::List)?
                }
                b'd' => {
                    let v = self.pop_mark()?;
                    self.push_container(Vec::new(), |_| Value::Dict(Vec::new()))?;
                    self.set_items(v)?
                }
                b'0' => {
                    self.pop()?;
                }
                b'2' => {
                    let n = self.copy_top()?;
                    self.push_node(n)?
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'a' => {
                    let v = self.pop()?;
                    self.append(vec![v])?
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    self.append(items)?
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    self.set_items(vec![k, v])?
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    self.set_items(items)?
                }
                b'b' => {
                    // BUILD sets attributes (e.g. a state dict's `_metadata`): not needed.
                    self.pop()?;
                }
                b'Q' => {
                    let pid = self.pop()?;
                    let n = leaf(persistent(pid.v)?);
                    self.charge(n.weight)?;
                    self.push_node(n)?
                }
                b'R' => {
                    let args = self.pop()?;
                    let f = self.pop()?;
                    let n = leaf(reduce(f.v, args.v)?);
                    self.charge(n.weight)?;
                    self.push_node(n)?
                }
                0x81 => {
                    let _args = self.pop()?;
                    let cls = self.pop()?;
                    let name = match cls.v {
                        Value::Global(g) => g,
                        _ => return Err("pickle NEWOBJ of something that is not a class".into()),
                    };
                    self.push(Value::Object(name))?
                }
                other => {
                    return Err(format!(
                        "unsupported pickle opcode 0x{other:02x} at byte {} (not one torch.save writes for a state dict)",
                        self.i - 1
                    ))
                }
            }
        }
    }
}

fn check_depth(depth: u32) -> Result<(), String> {
    if depth > MAX_DEPTH {
        return Err(format!(
            "pickle nests containers more than {MAX_DEPTH} deep: refused"
        ));
    }
    Ok(())
}

/// A container of `items`: one deeper than the deepest item, weighing them plus one value.
fn container(items: Vec<Node>, make: fn(Vec<Value>) -> Value) -> Result<Node, String> {
    let depth = items.iter().map(|n| n.depth).max().unwrap_or(0) + 1;
    check_depth(depth)?;
    let weight = NODE + items.iter().map(|n| n.weight).sum::<u64>();
    Ok(Node {
        v: make(items.into_iter().map(|n| n.v).collect()),
        depth,
        weight,
    })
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

/// Applies an allow-listed callable: the tensor rebuilders make a [`Value::Tensor`],
/// `OrderedDict()` an empty dict; the other allowed globals (`torch.device`, the tensor
/// classes) become opaque objects.
fn reduce(f: Value, args: Value) -> Result<Value, String> {
    let name = match &f {
        Value::Global(g) => g.as_str(),
        _ => return Err("pickle REDUCE of something that is not a global".into()),
    };
    let a = match &args {
        Value::Tuple(v) => v.as_slice(),
        _ => &[],
    };
    let dims = |v: Option<&Value>, what: &str| -> Result<Vec<usize>, String> {
        let l = v
            .and_then(Value::as_usize_list)
            .ok_or(format!("{name} without a {what} of non-negative integers"))?;
        if l.len() > MAX_DIMS {
            return Err(format!(
                "{name}: {what} has {} dimensions, more than {MAX_DIMS}",
                l.len()
            ));
        }
        Ok(l)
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
            let shape = dims(a.get(2), "shape")?;
            let stride = dims(a.get(3), "stride")?;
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
        "torch._utils._rebuild_parameter" | "torch._utils._rebuild_parameter_with_state" => {
            match a.first() {
                Some(t @ Value::Tensor(_)) => Ok(t.clone()),
                _ => Err(format!("{name} without a tensor")),
            }
        }
        "torch._tensor._rebuild_from_type_v2" => match (a.first(), a.get(2)) {
            (Some(inner @ Value::Global(g)), Some(inner_args))
                if g != "torch._tensor._rebuild_from_type_v2" =>
            {
                reduce(inner.clone(), inner_args.clone())
            }
            _ => Err(format!("{name} malformed")),
        },
        "collections.OrderedDict" => Ok(Value::Dict(Vec::new())),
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

    /// Protocol-2 header, `body`, STOP.
    fn stream(body: &[u8]) -> Vec<u8> {
        let mut v = b"\x80\x02".to_vec();
        v.extend_from_slice(body);
        v.push(b'.');
        v
    }

    #[test]
    fn globals_outside_the_allow_list_are_refused_by_name() {
        let e = parse(&stream(b"cos\nsystem\nX\x02\x00\x00\x00ls\x85R")).unwrap_err();
        assert!(
            e.contains("global \"os.system\"") && e.contains("refused"),
            "{e}"
        );
        // STACK_GLOBAL, under a key of an otherwise plain dict.
        let e = parse(&stream(
            b"}(X\x01\x00\x00\x00k\x8c\x08builtins\x8c\x04eval\x93u",
        ))
        .unwrap_err();
        assert!(e.contains("\"builtins.eval\""), "{e}");
        // Escapes in the name are quoted, not printed raw.
        let e = parse(&stream(b"cos\x1b[2J\nsystem\n")).unwrap_err();
        assert!(e.contains("\\u{1b}") && !e.contains('\x1b'), "{e}");
        assert!(parse(&stream(b"ccollections\nOrderedDict\n)R")).is_ok());
    }

    #[test]
    fn nesting_is_capped_without_recursion() {
        // 10^6 nested 1-tuples.
        let e = parse(&stream(
            &[b")".as_slice(), &b"\x85".repeat(1_000_000)].concat(),
        ))
        .unwrap_err();
        assert!(e.contains("more than 64 deep"), "{e}");
        // 50 000 nested dicts: {0: {0: {…}}} built by SETITEM from the innermost out.
        let body = [
            b"}".as_slice(),
            &b"K\x00}".repeat(50_000),
            &b"s".repeat(50_000),
        ]
        .concat();
        let e = parse(&stream(&body)).unwrap_err();
        assert!(e.contains("more than 64 deep"), "{e}");
        // Exactly at the cap is fine.
        let ok = [b")".as_slice(), &b"\x85".repeat(MAX_DEPTH as usize - 1)].concat();
        assert!(parse(&stream(&ok)).is_ok());
    }

    #[test]
    fn amplification_is_charged_against_a_budget() {
        // ] DUP APPEND, repeated: each step doubles the list.
        let mut body = b"]".to_vec();
        for _ in 0..60 {
            body.extend_from_slice(b"2a");
        }
        let e = parse(&stream(&body)).unwrap_err();
        assert!(e.contains("memory amplification"), "{e}");
        // PUT/GET doubling: memo 0 = [m0, m0], ...
        let mut body = b"]q\x00".to_vec();
        for _ in 0..60 {
            body.extend_from_slice(b"h\x00h\x00\x86q\x00");
        }
        let e = parse(&stream(&body)).unwrap_err();
        assert!(e.contains("memory amplification"), "{e}");
        // Lengths beyond the stream are "truncated", never a wrap-around.
        let e = parse(&stream(b"\x8d\xff\xff\xff\xff\xff\xff\xff\xff")).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
    }

    #[test]
    fn truncated_and_garbage_streams_are_errors() {
        assert!(parse(b"\x80\x02}q\x00(X\x01\x00").is_err());
        assert!(parse(b"\xff\xfe").is_err());
        assert!(parse(b"").is_err());
    }
}
