//! PyTorch checkpoints read without torch: the legacy (non-zip) and zip formats of `torch.save`,
//! through a small unpickler for the subset state dicts use; strided tensors made contiguous.
//!
//! Legacy format: a magic-number pickle, the protocol version, a sys-info dict, the state-dict
//! pickle (storages as persistent ids), the list of storage keys, then per storage a
//! little-endian u64 element count and the raw little-endian bytes. Zip format:
//! `<archive>/data.pkl` plus one `<archive>/data/<key>` entry per storage.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use super::graph::ParamValue;
use super::Error;
use crate::nn::Result;

/// A state dict: named tensors in file order, converted to contiguous f32.
#[derive(Debug, Clone, Default)]
pub struct StateDict {
    /// (name, value) in the order the checkpoint lists them; integer tensors (e.g.
    /// `num_batches_tracked`) are included, converted to f32.
    pub tensors: Vec<(String, ParamValue)>,
}

impl StateDict {
    /// The tensor called `name`.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.tensors.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// Reads a checkpoint in either format (detected from the file's first bytes).
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| crate::nn::Error::Io {
            context: format!("reading checkpoint {}", path.display()),
            source,
        })?;
        Self::from_bytes(&bytes).map_err(|detail| Error::Checkpoint {
            path: path.to_path_buf(),
            detail,
        })
    }

    /// Parses checkpoint bytes; the error is a description.
    pub fn from_bytes(bytes: &[u8]) -> std::result::Result<Self, String> {
        if bytes.starts_with(b"PK\x03\x04") {
            read_zip(bytes)
        } else {
            read_legacy(bytes)
        }
    }
}

/// Element types of storages.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Elem {
    F32,
    F64,
    F16,
    BF16,
    I64,
    I32,
    I16,
    I8,
    U8,
    Bool,
}

impl Elem {
    fn from_storage(name: &str) -> Option<Elem> {
        Some(match name {
            "FloatStorage" => Elem::F32,
            "DoubleStorage" => Elem::F64,
            "HalfStorage" => Elem::F16,
            "BFloat16Storage" => Elem::BF16,
            "LongStorage" => Elem::I64,
            "IntStorage" => Elem::I32,
            "ShortStorage" => Elem::I16,
            "CharStorage" => Elem::I8,
            "ByteStorage" => Elem::U8,
            "BoolStorage" => Elem::Bool,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Elem::F64 | Elem::I64 => 8,
            Elem::F32 | Elem::I32 => 4,
            Elem::F16 | Elem::BF16 | Elem::I16 => 2,
            Elem::I8 | Elem::U8 | Elem::Bool => 1,
        }
    }
    fn read(self, b: &[u8]) -> f32 {
        match self {
            Elem::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
            Elem::F64 => {
                f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
            }
            Elem::F16 => f16_to_f32(u16::from_le_bytes([b[0], b[1]])),
            Elem::BF16 => f32::from_bits((u16::from_le_bytes([b[0], b[1]]) as u32) << 16),
            Elem::I64 => {
                i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32
            }
            Elem::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f32,
            Elem::I16 => i16::from_le_bytes([b[0], b[1]]) as f32,
            Elem::I8 => b[0] as i8 as f32,
            Elem::U8 | Elem::Bool => b[0] as f32,
        }
    }
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match (exp, frac) {
        (0, 0) => sign,
        (0, f) => {
            // Subnormal: renormalize.
            let mut e = 127 - 15 + 1;
            let mut f = f;
            while f & 0x400 == 0 {
                f <<= 1;
                e -= 1;
            }
            sign | (e << 23) | ((f & 0x3ff) << 13)
        }
        (31, f) => sign | 0x7f80_0000 | (f << 13),
        (e, f) => sign | ((e + 127 - 15) << 23) | (f << 13),
    };
    f32::from_bits(bits)
}

/// A pickle value (the subset state dicts use; scalar payloads are kept for debugging output).
#[allow(dead_code)]
#[derive(Debug, Clone)]
enum Val {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Val>),
    List(Vec<Val>),
    Dict(Vec<(Val, Val)>),
    Global(String, String),
    Object(Box<Val>, Box<Val>),
    /// A storage reference: (key, element type, element count if given).
    Storage(String, Elem),
    Tensor(TensorRef),
    Mark,
}

#[derive(Debug, Clone)]
struct TensorRef {
    key: String,
    elem: Elem,
    offset: usize,
    size: Vec<usize>,
    stride: Vec<usize>,
}

struct Unpickler<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Val>,
    memo: HashMap<u32, Val>,
}

impl<'a> Unpickler<'a> {
    fn new(data: &'a [u8]) -> Self {
        Unpickler {
            data,
            pos: 0,
            stack: Vec::new(),
            memo: HashMap::new(),
        }
    }

    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        if n > self.data.len().saturating_sub(self.pos) {
            return Err(format!("pickle truncated at byte {}", self.pos));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u8(&mut self) -> std::result::Result<u8, String> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> std::result::Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> std::result::Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> std::result::Result<u64, String> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    fn line(&mut self) -> std::result::Result<String, String> {
        let start = self.pos;
        let rest = self.data.get(start..).unwrap_or_default();
        let len = rest
            .iter()
            .position(|&c| c == b'\n')
            .ok_or("the pickle ends inside a text line (truncated file)")?;
        self.pos = start + len + 1;
        Ok(String::from_utf8_lossy(&rest[..len]).into_owned())
    }
    fn pop(&mut self) -> std::result::Result<Val, String> {
        self.stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }
    fn pop_mark(&mut self) -> std::result::Result<Vec<Val>, String> {
        let i = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Val::Mark))
            .ok_or("pickle MARK missing")?;
        let items = self.stack.split_off(i + 1);
        self.stack.pop();
        Ok(items)
    }
    fn top_mut(&mut self) -> std::result::Result<&mut Val, String> {
        self.stack
            .last_mut()
            .ok_or_else(|| "pickle stack empty".to_string())
    }

    /// Runs until STOP and returns the result: each opcode is handled by the family it
    /// belongs to.
    fn load(&mut self) -> std::result::Result<Val, String> {
        loop {
            let op = self.u8()?;
            if op == b'.' {
                return self.pop(); // STOP
            }
            let handled = self.op_framing(op)?
                || self.op_container(op)?
                || self.op_memo(op)?
                || self.op_scalar(op)?
                || self.op_object(op)?
                || self.op_mutation(op)?;
            if !handled {
                return Err(format!(
                    "unsupported pickle opcode 0x{op:02x} at byte {}",
                    self.pos - 1
                ));
            }
        }
    }

    /// PROTO and FRAME: headers, skipped.
    /// Returns whether `op` is one of them.
    fn op_framing(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            0x80 => {
                self.u8()?;
            } // PROTO
            0x95 => {
                self.u64()?;
            } // FRAME
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Empty containers, MARK, and the tuples, lists and dicts built from the stack.
    /// Returns whether `op` is one of them.
    fn op_container(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            b'}' => self.stack.push(Val::Dict(Vec::new())),
            b']' => self.stack.push(Val::List(Vec::new())),
            b')' => self.stack.push(Val::Tuple(Vec::new())),
            b'(' => self.stack.push(Val::Mark),
            b't' => {
                let items = self.pop_mark()?;
                self.stack.push(Val::Tuple(items));
            }
            b'l' => {
                let items = self.pop_mark()?;
                self.stack.push(Val::List(items));
            }
            b'd' => {
                let items = self.pop_mark()?;
                let pairs = items
                    .chunks(2)
                    .filter(|c| c.len() == 2)
                    .map(|c| (c[0].clone(), c[1].clone()))
                    .collect();
                self.stack.push(Val::Dict(pairs));
            }
            0x85 => {
                let a = self.pop()?;
                self.stack.push(Val::Tuple(vec![a]));
            }
            0x86 => {
                let b = self.pop()?;
                let a = self.pop()?;
                self.stack.push(Val::Tuple(vec![a, b]));
            }
            0x87 => {
                let c = self.pop()?;
                let b = self.pop()?;
                let a = self.pop()?;
                self.stack.push(Val::Tuple(vec![a, b, c]));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// The memo: PUT (BINPUT, LONG_BINPUT, MEMOIZE) and GET (BINGET, LONG_BINGET).
    /// Returns whether `op` is one of them.
    fn op_memo(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            b'q' => {
                let i = self.u8()? as u32;
                let v = self.stack.last().cloned().ok_or("BINPUT on empty stack")?;
                self.memo.insert(i, v);
            }
            b'r' => {
                let i = self.u32()?;
                let v = self
                    .stack
                    .last()
                    .cloned()
                    .ok_or("LONG_BINPUT on empty stack")?;
                self.memo.insert(i, v);
            }
            0x94 => {
                let i = self.memo.len() as u32;
                let v = self.stack.last().cloned().ok_or("MEMOIZE on empty stack")?;
                self.memo.insert(i, v);
            }
            b'h' => {
                let i = self.u8()? as u32;
                self.stack
                    .push(self.memo.get(&i).cloned().ok_or("BINGET of unknown memo")?);
            }
            b'j' => {
                let i = self.u32()?;
                self.stack.push(
                    self.memo
                        .get(&i)
                        .cloned()
                        .ok_or("LONG_BINGET of unknown memo")?,
                );
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Strings, bytes, integers, floats, None and booleans.
    /// Returns whether `op` is one of them.
    fn op_scalar(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            0x8c => {
                let n = self.u8()? as usize;
                let s = String::from_utf8_lossy(self.take(n)?).into_owned();
                self.stack.push(Val::Str(s));
            }
            b'X' => {
                let n = self.u32()? as usize;
                let s = String::from_utf8_lossy(self.take(n)?).into_owned();
                self.stack.push(Val::Str(s));
            }
            0x8d => {
                let n = self.u64()? as usize;
                let s = String::from_utf8_lossy(self.take(n)?).into_owned();
                self.stack.push(Val::Str(s));
            }
            b'U' => {
                let n = self.u8()? as usize;
                let b = self.take(n)?.to_vec();
                self.stack.push(Val::Bytes(b));
            }
            b'T' => {
                let n = self.u32()? as usize;
                let b = self.take(n)?.to_vec();
                self.stack.push(Val::Bytes(b));
            }
            b'C' => {
                let n = self.u8()? as usize;
                let b = self.take(n)?.to_vec();
                self.stack.push(Val::Bytes(b));
            }
            b'J' => {
                let v = self.u32()? as i32 as i64;
                self.stack.push(Val::Int(v));
            }
            b'K' => {
                let v = self.u8()? as i64;
                self.stack.push(Val::Int(v));
            }
            b'M' => {
                let v = self.u16()? as i64;
                self.stack.push(Val::Int(v));
            }
            0x8a => {
                let n = self.u8()? as usize;
                let b = self.take(n)?;
                let mut v: i128 = 0;
                for (i, &byte) in b.iter().enumerate().take(16) {
                    v |= (byte as i128) << (8 * i);
                }
                if n > 0 && n < 16 && b[n - 1] & 0x80 != 0 {
                    v -= 1i128 << (8 * n);
                }
                self.stack.push(Val::Int(v as i64));
            }
            b'G' => {
                let b = self.take(8)?;
                let mut a = [0u8; 8];
                a.copy_from_slice(b);
                self.stack.push(Val::Float(f64::from_be_bytes(a)));
            }
            b'N' => self.stack.push(Val::None),
            0x88 => self.stack.push(Val::Bool(true)),
            0x89 => self.stack.push(Val::Bool(false)),
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Globals, REDUCE / NEWOBJ (the tensor and storage rebuilders) and persistent ids (storages).
    /// Returns whether `op` is one of them.
    fn op_object(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            b'c' => {
                let m = self.line()?;
                let n = self.line()?;
                self.stack.push(Val::Global(m, n));
            }
            0x93 => {
                let n = self.pop()?;
                let m = self.pop()?;
                match (m, n) {
                    (Val::Str(m), Val::Str(n)) => self.stack.push(Val::Global(m, n)),
                    _ => return Err("STACK_GLOBAL needs two strings".into()),
                }
            }
            b'Q' => {
                let pid = self.pop()?;
                self.stack.push(persistent(pid)?);
            }
            b'R' => {
                let args = self.pop()?;
                let func = self.pop()?;
                self.stack.push(reduce(func, args)?);
            }
            0x81 => {
                let args = self.pop()?;
                let cls = self.pop()?;
                self.stack.push(reduce(cls, args)?);
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// SETITEM(S), APPEND(S) into the container below, and BUILD (object state, ignored).
    /// Returns whether `op` is one of them.
    fn op_mutation(&mut self, op: u8) -> std::result::Result<bool, String> {
        match op {
            b'b' => {
                // BUILD: object state (e.g. an OrderedDict's _metadata); not needed.
                self.pop()?;
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                match self.top_mut()? {
                    Val::Dict(d) => d.push((k, v)),
                    _ => return Err("SETITEM on a non-dict".into()),
                }
            }
            b'u' => {
                let items = self.pop_mark()?;
                match self.top_mut()? {
                    Val::Dict(d) => {
                        for c in items.chunks(2).filter(|c| c.len() == 2) {
                            d.push((c[0].clone(), c[1].clone()));
                        }
                    }
                    _ => return Err("SETITEMS on a non-dict".into()),
                }
            }
            b'a' => {
                let v = self.pop()?;
                match self.top_mut()? {
                    Val::List(l) => l.push(v),
                    _ => return Err("APPEND on a non-list".into()),
                }
            }
            b'e' => {
                let items = self.pop_mark()?;
                match self.top_mut()? {
                    Val::List(l) => l.extend(items),
                    _ => return Err("APPENDS on a non-list".into()),
                }
            }
            _ => return Ok(false),
        }
        Ok(true)
    }
}

fn persistent(pid: Val) -> std::result::Result<Val, String> {
    // ('storage', storage_type, key, location, numel[, view_metadata])
    let Val::Tuple(t) = pid else {
        return Err("persistent id is not a tuple".into());
    };
    match t.as_slice() {
        [Val::Str(kind), Val::Global(_, ty), key, ..] if kind == "storage" => {
            let elem =
                Elem::from_storage(ty).ok_or_else(|| format!("unsupported storage type {ty}"))?;
            let key = match key {
                Val::Str(s) => s.clone(),
                Val::Int(i) => i.to_string(),
                _ => return Err("storage key is not a string".into()),
            };
            Ok(Val::Storage(key, elem))
        }
        _ => Err("unsupported persistent id".into()),
    }
}

fn ints(v: &Val) -> std::result::Result<Vec<usize>, String> {
    match v {
        Val::Tuple(t) | Val::List(t) => t
            .iter()
            .map(|x| match x {
                Val::Int(i) if *i >= 0 => Ok(*i as usize),
                _ => Err("tensor size/stride entry is not a non-negative int".to_string()),
            })
            .collect(),
        _ => Err("tensor size/stride is not a tuple".into()),
    }
}

fn reduce(func: Val, args: Val) -> std::result::Result<Val, String> {
    let Val::Global(m, n) = &func else {
        return Ok(Val::Object(Box::new(func), Box::new(args)));
    };
    let argv = match &args {
        Val::Tuple(t) => t.clone(),
        _ => vec![],
    };
    match (m.as_str(), n.as_str()) {
        ("torch._utils", "_rebuild_tensor_v2") | ("torch._utils", "_rebuild_tensor") => {
            let [Val::Storage(key, elem), Val::Int(off), size, stride, ..] = argv.as_slice() else {
                return Err("malformed _rebuild_tensor_v2 arguments".into());
            };
            Ok(Val::Tensor(TensorRef {
                key: key.clone(),
                elem: *elem,
                offset: *off as usize,
                size: ints(size)?,
                stride: ints(stride)?,
            }))
        }
        ("torch._utils", "_rebuild_parameter") => argv
            .into_iter()
            .next()
            .ok_or_else(|| "empty _rebuild_parameter".into()),
        ("collections", "OrderedDict") => Ok(Val::Dict(Vec::new())),
        _ => Ok(Val::Object(Box::new(func), Box::new(args))),
    }
}

/// Finds the state dict: the top-level dict, or its "state_dict" / "model" entry.
fn state_dict_entries(top: Val) -> std::result::Result<Vec<(String, TensorRef)>, String> {
    let Val::Dict(d) = top else {
        return Err("the checkpoint is not a dict".into());
    };
    for key in ["state_dict", "model"] {
        if let Some((_, v @ Val::Dict(_))) =
            d.iter().find(|(k, _)| matches!(k, Val::Str(s) if s == key))
        {
            return state_dict_entries(v.clone());
        }
    }
    let mut out = Vec::new();
    for (k, v) in d {
        if let (Val::Str(k), Val::Tensor(t)) = (k, v) {
            out.push((k, t));
        }
    }
    if out.is_empty() {
        return Err("the checkpoint holds no tensors".into());
    }
    Ok(out)
}

/// Gathers a strided tensor into contiguous row-major f32 values.
fn materialize(t: &TensorRef, storage: &[u8]) -> std::result::Result<ParamValue, String> {
    let es = t.elem.size();
    if t.size.len() != t.stride.len() {
        return Err("size and stride ranks differ".into());
    }
    // Sizes come from the file: checked arithmetic, and no tensor larger than its storage,
    // so a header claiming 10^12 elements is refused before anything is allocated.
    let too_big = || {
        format!(
            "tensor of size {:?} and stride {:?} overflows",
            t.size, t.stride
        )
    };
    let n = t
        .size
        .iter()
        .try_fold(1usize, |a, &s| a.checked_mul(s))
        .ok_or_else(too_big)?;
    if n > storage.len() / es {
        return Err(format!(
            "tensor of {n} elements ({:?}) is larger than its storage of {} elements",
            t.size,
            storage.len() / es
        ));
    }
    let mut max_index = t.offset;
    for (s, st) in t.size.iter().zip(&t.stride) {
        let reach = s.saturating_sub(1).checked_mul(*st).ok_or_else(too_big)?;
        max_index = max_index.checked_add(reach).ok_or_else(too_big)?;
    }
    if n > 0
        && max_index
            .checked_add(1)
            .and_then(|m| m.checked_mul(es))
            .is_none_or(|b| b > storage.len())
    {
        return Err(format!(
            "tensor reaches element {max_index} of a storage of {} elements",
            storage.len() / es
        ));
    }
    let mut data = Vec::with_capacity(n);
    let rank = t.size.len();
    let mut idx = vec![0usize; rank];
    for _ in 0..n {
        let off = t.offset + idx.iter().zip(&t.stride).map(|(i, s)| i * s).sum::<usize>();
        data.push(t.elem.read(&storage[off * es..off * es + es]));
        for ax in (0..rank).rev() {
            idx[ax] += 1;
            if idx[ax] < t.size[ax] {
                break;
            }
            idx[ax] = 0;
        }
    }
    Ok(ParamValue {
        shape: t.size.clone(),
        data,
    })
}

fn read_legacy(bytes: &[u8]) -> std::result::Result<StateDict, String> {
    let mut u = Unpickler::new(bytes);
    let magic = u.load()?;
    // torch's magic number 0x1950a86a20f9469cfc6c, truncated to its low 64 bits by LONG1 parsing.
    if !matches!(magic, Val::Int(m) if m as u64 == 0xa86a_20f9_469c_fc6c) {
        return Err("not a PyTorch checkpoint (wrong magic number)".into());
    }
    let _protocol = u.load()?;
    let _sys_info = u.load()?;
    let top = u.load()?;
    let keys = match u.load()? {
        Val::List(l) => l
            .into_iter()
            .map(|k| match k {
                Val::Str(s) => Ok(s),
                _ => Err("storage key is not a string".to_string()),
            })
            .collect::<std::result::Result<Vec<_>, _>>()?,
        _ => return Err("storage key list missing: not a legacy torch checkpoint".into()),
    };
    let entries = state_dict_entries(top)?;
    let elem_of: HashMap<&str, Elem> = entries
        .iter()
        .map(|(_, t)| (t.key.as_str(), t.elem))
        .collect();
    let mut storages: HashMap<String, &[u8]> = HashMap::new();
    let mut pos = u.pos;
    for key in &keys {
        if pos + 8 > bytes.len() {
            return Err(format!("storage {key} truncated"));
        }
        let mut a = [0u8; 8];
        a.copy_from_slice(&bytes[pos..pos + 8]);
        let count = u64::from_le_bytes(a) as usize;
        pos += 8;
        let es = elem_of.get(key.as_str()).map(|e| e.size()).unwrap_or(4);
        let len = count
            .checked_mul(es)
            .filter(|&l| l <= bytes.len() - pos)
            .ok_or_else(|| {
                format!("storage {key} claims {count} elements: truncated or corrupt")
            })?;
        storages.insert(key.clone(), &bytes[pos..pos + len]);
        pos += len;
    }
    let mut tensors = Vec::new();
    for (name, t) in entries {
        let s = storages
            .get(&t.key)
            .ok_or_else(|| format!("storage {} of {name} missing", t.key))?;
        tensors.push((
            name.clone(),
            materialize(&t, s).map_err(|e| format!("{name}: {e}"))?,
        ));
    }
    Ok(StateDict { tensors })
}

fn read_zip(bytes: &[u8]) -> std::result::Result<StateDict, String> {
    let mut z = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| e.to_string())?;
    let pkl_name = (0..z.len())
        .filter_map(|i| z.name_for_index(i).map(|s| s.to_string()))
        .find(|n| n.ends_with("data.pkl"))
        .ok_or("zip checkpoint without data.pkl")?;
    let prefix = pkl_name.trim_end_matches("data.pkl").to_string();
    let mut pkl = Vec::new();
    z.by_name(&pkl_name)
        .map_err(|e| e.to_string())?
        .read_to_end(&mut pkl)
        .map_err(|e| e.to_string())?;
    let top = Unpickler::new(&pkl).load()?;
    let entries = state_dict_entries(top)?;
    let mut cache: HashMap<String, Vec<u8>> = HashMap::new();
    let mut tensors = Vec::new();
    for (name, t) in entries {
        if !cache.contains_key(&t.key) {
            let mut buf = Vec::new();
            z.by_name(&format!("{prefix}data/{}", t.key))
                .map_err(|e| format!("storage {} of {name}: {e}", t.key))?
                .read_to_end(&mut buf)
                .map_err(|e| e.to_string())?;
            cache.insert(t.key.clone(), buf);
        }
        tensors.push((
            name.clone(),
            materialize(&t, &cache[&t.key]).map_err(|e| format!("{name}: {e}"))?,
        ));
    }
    Ok(StateDict { tensors })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_floats_convert_exactly() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8); // smallest subnormal
        assert!(f16_to_f32(0x7c00).is_infinite());
    }

    #[test]
    fn strided_views_are_gathered_row_major() {
        // A 2x2 view with strides (1, 2) of storage [0, 1, 2, 3] is its transpose.
        let t = TensorRef {
            key: "0".into(),
            elem: Elem::F32,
            offset: 0,
            size: vec![2, 2],
            stride: vec![1, 2],
        };
        let bytes: Vec<u8> = [0f32, 1.0, 2.0, 3.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            materialize(&t, &bytes).unwrap().data,
            vec![0.0, 2.0, 1.0, 3.0]
        );
        let far = TensorRef { offset: 3, ..t };
        assert!(materialize(&far, &bytes)
            .unwrap_err()
            .contains("storage of 4 elements"));
    }
}
