//! A pickle reader restricted to what a PyTorch state dict needs.
//!
//! It never calls anything: the few allowed globals become inert values and `REDUCE` of an
//! allowed callable builds a description (a tensor reference, an empty dict). Every other
//! global, callable or opcode is refused by name. Lengths read from the stream are checked
//! against the bytes left before anything is allocated.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::rc::Rc;

/// A storage element type named by a `torch.<Name>Storage` global: torch's dtype name
/// (`float32`...) and the element size in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct StorageType {
    pub name: &'static str,
    pub elem_size: usize,
}

/// Storage globals accepted as inert type markers, with torch's dtype name and element size.
/// Non-float types are accepted here (optimizer states have them) and refused only if a
/// selected weight tensor uses one.
const STORAGE_TYPES: &[(&str, &str, usize)] = &[
    ("FloatStorage", "float32", 4),
    ("HalfStorage", "float16", 2),
    ("BFloat16Storage", "bfloat16", 2),
    ("DoubleStorage", "float64", 8),
    ("LongStorage", "int64", 8),
    ("IntStorage", "int32", 4),
    ("ShortStorage", "int16", 2),
    ("CharStorage", "int8", 1),
    ("ByteStorage", "uint8", 1),
    ("BoolStorage", "bool", 1),
];

/// A callable the reader knows how to interpret (never executes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Callable {
    OrderedDict,
    RebuildTensorV2,
    RebuildParameter,
}

/// Reference to a storage record of the archive (`data/<key>`).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct StorageRef {
    pub ty: StorageType,
    pub key: String,
    pub numel: usize,
}

/// A tensor view on a storage: offset, size and stride in elements.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct TensorRef {
    pub storage: StorageRef,
    pub offset: usize,
    pub size: Vec<usize>,
    pub stride: Vec<usize>,
}

/// A dict, in insertion order (Python dicts and OrderedDicts both keep it).
pub(crate) type Dict = Rc<RefCell<Vec<(Value, Value)>>>;
type List = Rc<RefCell<Vec<Value>>>;

/// A value on the pickle stack.
#[derive(Clone, Debug)]
pub(crate) enum Value {
    None,
    Bool(bool),
    Int(i64),
    // Floats occur (optimizer settings, metrics) but never matter.
    Float,
    Str(String),
    Tuple(Rc<Vec<Value>>),
    List(List),
    Dict(Dict),
    Storage(StorageType),
    Callable(Callable),
    PersistentStorage(StorageRef),
    Tensor(Rc<TensorRef>),
}

/// Dropping iteratively: a hostile pickle can nest a million tuples in a megabyte, and the
/// default recursive drop would overflow the stack.
impl Drop for Value {
    fn drop(&mut self) {
        let mut pending = Vec::new();
        self.take_children(&mut pending);
        while let Some(mut v) = pending.pop() {
            v.take_children(&mut pending);
        }
    }
}

impl Value {
    /// Moves the children of a container that nothing else references into `out`.
    fn take_children(&mut self, out: &mut Vec<Value>) {
        match self {
            Value::Tuple(items) => {
                if let Some(items) = Rc::get_mut(items) {
                    out.append(items);
                }
            }
            Value::List(items) if Rc::strong_count(items) == 1 => {
                out.append(&mut items.borrow_mut());
            }
            Value::Dict(entries) if Rc::strong_count(entries) == 1 => {
                for (k, v) in entries.borrow_mut().drain(..) {
                    out.push(k);
                    out.push(v);
                }
            }
            _ => {}
        }
    }

    /// A short Python-like type name for error messages.
    pub(crate) fn kind(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) => "int",
            Value::Float => "float",
            Value::Str(_) => "str",
            Value::Tuple(_) => "tuple",
            Value::List(_) => "list",
            Value::Dict(_) => "dict",
            Value::Storage(_) => "storage type",
            Value::Callable(_) => "callable",
            Value::PersistentStorage(_) => "storage",
            Value::Tensor(_) => "tensor",
        }
    }
}

/// Why a pickle was not accepted.
#[derive(Debug, PartialEq)]
pub(crate) enum PickleError {
    /// Malformed stream (truncation, stack underflow, wrong argument types...).
    Malformed(String),
    /// A global, callable or opcode outside the allowed subset.
    Refused(String),
}

type Result<T> = std::result::Result<T, PickleError>;

fn malformed<T>(pos: usize, msg: impl std::fmt::Display) -> Result<T> {
    Err(PickleError::Malformed(format!("pickle byte {pos}: {msg}")))
}

/// One stack slot: a value or a MARK.
enum Slot {
    Mark,
    Value(Value),
}

struct Machine<'a> {
    bytes: &'a [u8],
    pos: usize,
    stack: Vec<Slot>,
    memo: HashMap<u32, Value>,
    /// Every storage record seen, by key.
    storages: BTreeMap<String, StorageType>,
}

/// The result of one pickle.
pub(crate) struct Pickle {
    /// The unpickled object.
    pub value: Value,
    /// Bytes the pickle occupied (up to and including STOP).
    pub used: usize,
    /// Storage element types by key, for every storage record the pickle holds.
    pub storages: BTreeMap<String, StorageType>,
}

impl<'a> Machine<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        let start = self.pos;
        match start.checked_add(n) {
            Some(end) if end <= self.bytes.len() => {
                self.pos = end;
                Ok(&self.bytes[start..end])
            }
            _ => malformed(
                start,
                format!(
                    "needs {n} bytes, {} left (truncated?)",
                    self.bytes.len() - start
                ),
            ),
        }
    }

    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self) -> Result<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }

    fn line(&mut self) -> Result<&'a str> {
        let start = self.pos;
        let rest = &self.bytes[start..];
        let Some(len) = rest.iter().position(|&b| b == b'\n') else {
            return malformed(start, "unterminated text line");
        };
        self.pos = start + len + 1;
        std::str::from_utf8(&rest[..len]).or_else(|_| malformed(start, "text line is not UTF-8"))
    }

    fn string(&mut self, len: u64) -> Result<Value> {
        let at = self.pos;
        let len = usize::try_from(len).or_else(|_| malformed(at, "string length too large"))?;
        let b = self.take(len)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(Value::Str(s.to_owned())),
            Err(_) => malformed(at, "string is not UTF-8"),
        }
    }

    fn push(&mut self, v: Value) {
        self.stack.push(Slot::Value(v));
    }

    fn pop(&mut self, at: usize) -> Result<Value> {
        match self.stack.pop() {
            Some(Slot::Value(v)) => Ok(v),
            Some(Slot::Mark) => malformed(at, "unexpected MARK on the stack"),
            None => malformed(at, "stack underflow"),
        }
    }

    fn top(&mut self, at: usize) -> Result<&mut Value> {
        match self.stack.last_mut() {
            Some(Slot::Value(v)) => Ok(v),
            _ => malformed(at, "stack underflow"),
        }
    }

    /// Pops everything down to (and including) the last MARK.
    fn pop_to_mark(&mut self, at: usize) -> Result<Vec<Value>> {
        let Some(mark) = self.stack.iter().rposition(|s| matches!(s, Slot::Mark)) else {
            return malformed(at, "no MARK on the stack");
        };
        let items = self.stack.split_off(mark + 1);
        self.stack.pop();
        Ok(items
            .into_iter()
            .map(|s| match s {
                Slot::Value(v) => v,
                Slot::Mark => Value::None, // unreachable: `mark` is the last MARK
            })
            .collect())
    }

    fn memo_put(&mut self, at: usize, index: u32) -> Result<()> {
        let v = match self.stack.last() {
            Some(Slot::Value(v)) => v.clone(),
            _ => return malformed(at, "memoizing an empty stack"),
        };
        self.memo.insert(index, v);
        Ok(())
    }

    fn memo_get(&mut self, at: usize, index: u32) -> Result<()> {
        match self.memo.get(&index) {
            Some(v) => {
                let v = v.clone();
                self.push(v);
                Ok(())
            }
            None => malformed(at, format!("memo index {index} was never stored")),
        }
    }

    fn set_items(&mut self, at: usize, items: Vec<Value>) -> Result<()> {
        if !items.len().is_multiple_of(2) {
            return malformed(at, "SETITEMS with an odd number of items");
        }
        let Value::Dict(d) = self.top(at)? else {
            return malformed(at, "SETITEM(S) on a non-dict");
        };
        let d = d.clone();
        let mut d = d.borrow_mut();
        let mut it = items.into_iter();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            d.push((k, v));
        }
        Ok(())
    }

    fn append(&mut self, at: usize, items: Vec<Value>) -> Result<()> {
        let Value::List(l) = self.top(at)? else {
            return malformed(at, "APPEND(S) on a non-list");
        };
        l.borrow_mut().extend(items);
        Ok(())
    }

    fn run(&mut self) -> Result<Value> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    let proto = self.u8()?;
                    if proto > 5 {
                        return malformed(at, format!("unsupported pickle protocol {proto}"));
                    }
                }
                0x95 => {
                    // FRAME: a length hint only; the data follows inline.
                    self.u64()?;
                }
                b'.' => return self.pop(at),
                b'(' => self.stack.push(Slot::Mark),
                b'}' => self.push(Value::Dict(Rc::default())),
                b']' => self.push(Value::List(Rc::default())),
                b')' => self.push(Value::Tuple(Rc::default())),
                b'N' => self.push(Value::None),
                0x88 => self.push(Value::Bool(true)),
                0x89 => self.push(Value::Bool(false)),
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v.into()))
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Value::Int(v.into()))
                }
                b'J' => {
                    let v = self.u32()? as i32;
                    self.push(Value::Int(v.into()))
                }
                0x8a => {
                    // LONG1: little-endian two's complement of n <= 8 bytes.
                    let n = usize::from(self.u8()?);
                    if n > 8 {
                        return malformed(at, format!("LONG1 of {n} bytes exceeds 64 bits"));
                    }
                    let b = self.take(n)?;
                    let mut a = if b.last().is_some_and(|&x| x & 0x80 != 0) {
                        [0xffu8; 8]
                    } else {
                        [0u8; 8]
                    };
                    a[..n].copy_from_slice(b);
                    self.push(Value::Int(i64::from_le_bytes(a)))
                }
                b'G' => {
                    self.take(8)?;
                    self.push(Value::Float)
                }
                b'X' => {
                    let n = self.u32()?;
                    let v = self.string(n.into())?;
                    self.push(v)
                }
                0x8c => {
                    let n = self.u8()?;
                    let v = self.string(n.into())?;
                    self.push(v)
                }
                0x8d => {
                    let n = self.u64()?;
                    let v = self.string(n)?;
                    self.push(v)
                }
                b't' => {
                    let items = self.pop_to_mark(at)?;
                    self.push(Value::Tuple(Rc::new(items)))
                }
                0x85..=0x87 => {
                    let n = usize::from(op - 0x84);
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop(at)?);
                    }
                    items.reverse();
                    self.push(Value::Tuple(Rc::new(items)))
                }
                b'l' => {
                    let items = self.pop_to_mark(at)?;
                    self.push(Value::List(Rc::new(RefCell::new(items))))
                }
                b'd' => {
                    let items = self.pop_to_mark(at)?;
                    self.push(Value::Dict(Rc::default()));
                    self.set_items(at, items)?;
                }
                b's' => {
                    let v = self.pop(at)?;
                    let k = self.pop(at)?;
                    self.set_items(at, vec![k, v])?;
                }
                b'u' => {
                    let items = self.pop_to_mark(at)?;
                    self.set_items(at, items)?;
                }
                b'a' => {
                    let v = self.pop(at)?;
                    self.append(at, vec![v])?;
                }
                b'e' => {
                    let items = self.pop_to_mark(at)?;
                    self.append(at, items)?;
                }
                b'0' => {
                    self.pop(at)?;
                }
                b'1' => {
                    self.pop_to_mark(at)?;
                }
                b'q' => {
                    let i = self.u8()?;
                    self.memo_put(at, i.into())?
                }
                b'r' => {
                    let i = self.u32()?;
                    self.memo_put(at, i)?
                }
                0x94 => {
                    let i = u32::try_from(self.memo.len())
                        .or_else(|_| malformed(at, "memo overflow"))?;
                    self.memo_put(at, i)?
                }
                b'h' => {
                    let i = self.u8()?;
                    self.memo_get(at, i.into())?
                }
                b'j' => {
                    let i = self.u32()?;
                    self.memo_get(at, i)?
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let v = global(module, name)?;
                    self.push(v)
                }
                0x93 => {
                    let name = self.pop(at)?;
                    let module = self.pop(at)?;
                    let (Value::Str(module), Value::Str(name)) = (&module, &name) else {
                        return malformed(at, "STACK_GLOBAL needs two strings");
                    };
                    let v = global(module, name)?;
                    self.push(v)
                }
                b'Q' => {
                    let pid = self.pop(at)?;
                    let v = persistent_storage(at, pid)?;
                    if let Value::PersistentStorage(s) = &v {
                        self.storages.insert(s.key.clone(), s.ty);
                    }
                    self.push(v)
                }
                b'R' => {
                    let args = self.pop(at)?;
                    let func = self.pop(at)?;
                    let v = reduce(at, func, args)?;
                    self.push(v)
                }
                b'b' => {
                    // BUILD sets attributes (OrderedDict `_metadata`, tensor state): not needed.
                    let _state = self.pop(at)?;
                    match self.top(at)? {
                        Value::Dict(_) | Value::Tensor(_) => {}
                        other => {
                            return Err(PickleError::Refused(format!(
                                "BUILD on a {} at pickle byte {at}",
                                other.kind()
                            )))
                        }
                    }
                }
                other => {
                    return Err(PickleError::Refused(format!(
                    "pickle opcode {} (0x{other:02x}) at byte {at} is not allowed in a state dict",
                    opcode_name(other)
                )))
                }
            }
        }
    }
}

/// Python's name for an opcode, for error messages.
fn opcode_name(op: u8) -> String {
    let name = match op {
        b'i' => "INST",
        b'o' => "OBJ",
        0x81 => "NEWOBJ",
        0x92 => "NEWOBJ_EX",
        b'P' => "PERSID",
        b'I' => "INT",
        b'L' => "LONG",
        b'S' => "STRING",
        b'V' => "UNICODE",
        b'B' => "BINBYTES",
        b'C' => "SHORT_BINBYTES",
        0x8b => "LONG4",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        b'2' => "DUP",
        b'F' => "FLOAT",
        b'g' => "GET",
        b'p' => "PUT",
        _ => "unknown",
    };
    name.to_owned()
}

/// Resolves a GLOBAL against the allow-list.
fn global(module: &str, name: &str) -> Result<Value> {
    match (module, name) {
        ("collections", "OrderedDict") => Ok(Value::Callable(Callable::OrderedDict)),
        ("torch._utils", "_rebuild_tensor_v2") => Ok(Value::Callable(Callable::RebuildTensorV2)),
        ("torch._utils", "_rebuild_parameter") => Ok(Value::Callable(Callable::RebuildParameter)),
        ("torch", storage) => STORAGE_TYPES
            .iter()
            .find(|(n, _, _)| *n == storage)
            .map(|&(_, name, elem_size)| Value::Storage(StorageType { name, elem_size }))
            .ok_or_else(|| PickleError::Refused(format!("global torch.{storage} is not allowed"))),
        _ => Err(PickleError::Refused(format!(
            "global {module}.{name} is not allowed (only what a state dict needs is loaded)"
        ))),
    }
}

fn as_usize(at: usize, v: &Value, what: &str) -> Result<usize> {
    match v {
        Value::Int(i) => {
            usize::try_from(*i).or_else(|_| malformed(at, format!("{what} is negative ({i})")))
        }
        other => malformed(at, format!("{what} must be an int, found {}", other.kind())),
    }
}

fn as_usizes(at: usize, v: &Value, what: &str) -> Result<Vec<usize>> {
    match v {
        Value::Tuple(items) => items.iter().map(|x| as_usize(at, x, what)).collect(),
        other => malformed(
            at,
            format!("{what} must be a tuple, found {}", other.kind()),
        ),
    }
}

/// BINPERSID: `('storage', <storage type>, key, location, numel)` as `torch.save` writes it
/// in zip archives; the legacy format appends a view-metadata slot that must be `None`.
fn persistent_storage(at: usize, pid: Value) -> Result<Value> {
    let Value::Tuple(t) = &pid else {
        return malformed(
            at,
            format!("persistent id must be a tuple, found {}", pid.kind()),
        );
    };
    let record = match t.as_slice() {
        [record @ .., Value::None] if record.len() == 5 => record,
        record => record,
    };
    match record {
        [Value::Str(tag), Value::Storage(ty), Value::Str(key), Value::Str(_location), numel]
            if tag == "storage" =>
        {
            Ok(Value::PersistentStorage(StorageRef {
                ty: *ty,
                key: key.clone(),
                numel: as_usize(at, numel, "storage size")?,
            }))
        }
        _ => Err(PickleError::Refused(format!(
            "persistent id at pickle byte {at} is not a ('storage', type, key, location, size) record"
        ))),
    }
}

/// REDUCE: interprets the allowed callables; everything else is refused.
fn reduce(at: usize, func: Value, args: Value) -> Result<Value> {
    let Value::Callable(c) = func else {
        return Err(PickleError::Refused(format!(
            "REDUCE of a {} at pickle byte {at}: only allowed callables can be called",
            func.kind()
        )));
    };
    let Value::Tuple(args) = &args else {
        return malformed(at, "REDUCE arguments must be a tuple");
    };
    match c {
        Callable::OrderedDict => {
            if !args.is_empty() {
                return malformed(at, "OrderedDict() with arguments");
            }
            Ok(Value::Dict(Rc::default()))
        }
        Callable::RebuildParameter => match args.first() {
            Some(Value::Tensor(t)) if (2..=3).contains(&args.len()) => Ok(Value::Tensor(t.clone())),
            _ => malformed(
                at,
                "_rebuild_parameter needs (tensor, requires_grad, hooks)",
            ),
        },
        Callable::RebuildTensorV2 => {
            // (storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])
            if !(6..=7).contains(&args.len()) {
                return malformed(
                    at,
                    format!(
                        "_rebuild_tensor_v2 takes 6 or 7 arguments, got {}",
                        args.len()
                    ),
                );
            }
            let Value::PersistentStorage(storage) = &args[0] else {
                return malformed(at, "_rebuild_tensor_v2: first argument is not a storage");
            };
            let offset = as_usize(at, &args[1], "storage offset")?;
            let size = as_usizes(at, &args[2], "tensor size")?;
            let stride = as_usizes(at, &args[3], "tensor stride")?;
            if size.len() != stride.len() {
                return malformed(
                    at,
                    format!("size {size:?} and stride {stride:?} differ in length"),
                );
            }
            Ok(Value::Tensor(Rc::new(TensorRef {
                storage: storage.clone(),
                offset,
                size,
                stride,
            })))
        }
    }
}

/// Runs the pickle at the start of `bytes`; returns its value and the number of bytes it
/// used (the legacy torch format writes several pickles back to back).
pub(crate) fn load_prefix(bytes: &[u8]) -> std::result::Result<Pickle, PickleError> {
    let mut m = Machine {
        bytes,
        pos: 0,
        stack: Vec::new(),
        memo: HashMap::new(),
        storages: BTreeMap::new(),
    };
    let value = m.run()?;
    Ok(Pickle {
        value,
        used: m.pos,
        storages: std::mem::take(&mut m.storages),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(bytes: &[u8]) -> std::result::Result<Value, PickleError> {
        load_prefix(bytes).map(|p| p.value)
    }

    /// A state dict `{"a.w": tensor(storage "0", offset 1, size (2, 3), stride (1, 2))}`
    /// written the way `torch.save` (protocol 2) writes it.
    pub(crate) fn state_dict_pickle() -> Vec<u8> {
        let mut p = vec![0x80, 2];
        p.extend_from_slice(b"ccollections\nOrderedDict\nq\x00)Rq\x01(");
        p.extend_from_slice(b"X\x03\x00\x00\x00a.wq\x02");
        p.extend_from_slice(b"ctorch._utils\n_rebuild_tensor_v2\nq\x03((X\x07\x00\x00\x00storageq\x04ctorch\nFloatStorage\nq\x05X\x01\x00\x00\x000X\x03\x00\x00\x00cpuK\x07tQK\x01K\x02K\x03\x86K\x01K\x02\x86\x89h\x00)Rq\x06tRq\x07");
        p.extend_from_slice(b"u}q\x08bq\x09.");
        p
    }

    #[test]
    fn reads_a_torch_style_state_dict() {
        let v = load(&state_dict_pickle()).unwrap();
        let Value::Dict(d) = &v else {
            panic!("not a dict: {v:?}")
        };
        let d = d.borrow();
        assert_eq!(d.len(), 1);
        let (Value::Str(k), Value::Tensor(t)) = &d[0] else {
            panic!("{:?}", d[0])
        };
        assert_eq!(k, "a.w");
        assert_eq!(t.storage.key, "0");
        assert_eq!(t.storage.numel, 7);
        assert_eq!(
            (t.offset, t.size.clone(), t.stride.clone()),
            (1, vec![2, 3], vec![1, 2])
        );
    }

    #[test]
    fn refuses_os_system_global() {
        let p = b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85Rq\x02.";
        let err = load(p).unwrap_err();
        assert_eq!(
            err,
            PickleError::Refused(
                "global os.system is not allowed (only what a state dict needs is loaded)".into()
            )
        );
    }

    #[test]
    fn refuses_stack_global_and_reduce_of_non_callables() {
        let p = b"\x80\x04\x8c\x08builtins\x8c\x04eval\x93.";
        match load(p).unwrap_err() {
            PickleError::Refused(m) => assert!(m.contains("builtins.eval"), "{m}"),
            e => panic!("{e:?}"),
        }
        // REDUCE of a storage type (allowed global, but not a callable).
        let p = b"\x80\x02ctorch\nFloatStorage\n)R.";
        match load(p).unwrap_err() {
            PickleError::Refused(m) => assert!(m.contains("REDUCE of a storage type"), "{m}"),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn refuses_unknown_opcodes_by_name() {
        match load(b"\x80\x02(cos\nsystem\no.").unwrap_err() {
            PickleError::Refused(m) => assert!(m.contains("os.system"), "{m}"),
            e => panic!("{e:?}"),
        }
        match load(b"\x80\x02]\x81.").unwrap_err() {
            PickleError::Refused(m) => assert!(m.contains("NEWOBJ (0x81)"), "{m}"),
            e => panic!("{e:?}"),
        }
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let p = state_dict_pickle();
        for n in 0..p.len() {
            assert!(load(&p[..n]).is_err(), "prefix of {n} bytes accepted");
        }
    }

    #[test]
    fn huge_lengths_are_checked_before_allocation() {
        let err = load(b"\x80\x04\x8d\xff\xff\xff\xff\xff\xff\xff\x7f").unwrap_err();
        assert!(
            matches!(err, PickleError::Malformed(ref m) if m.contains("truncated")),
            "{err:?}"
        );
        let err = load(b"\x80\x02X\xff\xff\xff\xffab").unwrap_err();
        assert!(matches!(err, PickleError::Malformed(_)), "{err:?}");
    }

    #[test]
    fn deep_nesting_does_not_overflow_the_stack() {
        let mut p = vec![0x80, 2, b')'];
        p.extend(std::iter::repeat_n(0x85u8, 1_000_000)); // TUPLE1, a million times
        p.extend_from_slice(b"]q\x00h\x00a"); // and a list containing itself
        p.push(b'.');
        let v = load(&p).unwrap();
        assert!(matches!(v, Value::List(_)), "{}", v.kind());
        drop(v);
        let mut p = vec![0x80, 2, b')'];
        p.extend(std::iter::repeat_n(0x85u8, 1_000_000));
        p.push(b'.');
        assert!(matches!(load(&p).unwrap(), Value::Tuple(_)));
    }

    #[test]
    fn long1_and_binint_signs() {
        let v = load(b"\x80\x02\x8a\x02\xff\x7f.").unwrap();
        assert!(matches!(v, Value::Int(32767)), "{v:?}");
        let v = load(b"\x80\x02\x8a\x01\xff.").unwrap();
        assert!(matches!(v, Value::Int(-1)), "{v:?}");
        let v = load(b"\x80\x02J\xfe\xff\xff\xff.").unwrap();
        assert!(matches!(v, Value::Int(-2)), "{v:?}");
        assert!(load(b"\x80\x02\x8a\x09\x00\x00\x00\x00\x00\x00\x00\x00\x01.").is_err());
    }

    #[test]
    fn memo_shares_containers_mutated_after_memoizing() {
        // d = {}; memo[0] = d; d["k"] = 1; return (d_from_memo,)
        let v = load(b"\x80\x02}q\x00X\x01\x00\x00\x00kK\x01s0h\x00\x85.").unwrap();
        let Value::Tuple(t) = &v else { panic!() };
        let Value::Dict(d) = &t[0] else { panic!() };
        assert_eq!(d.borrow().len(), 1);
    }
}
