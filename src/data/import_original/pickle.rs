//! A safe reader for exactly the pickle subset that the paper's recorded dataset uses
//! (docs/original-code.md §1.2 "Serialisation"): Python 2 `cPickle` protocol 0, and protocols 1–4
//! for files a user re-saved. It rebuilds numpy arrays and scalars of bool/int/uint/float dtypes
//! through a whitelist of numpy's reconstruction hooks and plain lists, tuples, dicts, strings,
//! ints, floats, bools and None.
//!
//! Nothing a pickle names is ever imported or called: a GLOBAL is only compared against the
//! whitelist below, and REDUCE/BUILD are interpreted by this module for those few callables.
//! Anything else (another global, REDUCE of a non-whitelisted callable, BUILD on a plain object,
//! INST/OBJ/NEWOBJ, persistent ids, extension codes, protocol 5 buffers) is refused with an
//! error that names the opcode or the global and its byte offset.
//!
//! Whitelisted globals (module, name):
//! - `numpy.core.multiarray` / `numpy._core.multiarray` `_reconstruct` and `scalar`
//!   (Python 2 numpy writes the former, numpy ≥ 2 under Python 3 the latter);
//! - `numpy` `ndarray` and `dtype`;
//! - `_codecs` `encode` (Python 3 writes `bytes` as `_codecs.encode(str, 'latin1')` in protocols
//!   0–2), and `__builtin__`/`builtins` `bytes` (the empty `bytes` of Python 3, protocols 0–2).
//!
//! Hostile input: every resource the reader spends is bounded by the input's length and by the
//! `MAX_*` limits below, each checked *before* it allocates, so that any byte string is refused
//! (with its byte offset, the opcode and the limit) in time and memory linear in its length;
//! nothing recurses deeper than [`MAX_NESTING`] (neither building, converting nor dropping):
//! - memo ids must be dense ([`MAX_MEMO_SKIPPED_IDS`], [`MAX_MEMO_ENTRIES`]); a GET of an id
//!   never stored is refused;
//! - containers nest at most [`MAX_NESTING`] deep, measured while parsing; a list or dict can
//!   only be changed before it is placed inside another object (what every pickler writes), so
//!   the measured depths are exact and reference cycles cannot be built except a container
//!   holding itself, which the conversion refuses;
//! - the stack and MARK frames hold at most [`MAX_STACK_OBJECTS`] objects;
//! - dicts are hashed (insertion order kept), keys are at most [`MAX_KEY_BYTES`];
//! - a declared length (strings, bytes, long ints) is checked against the rest of the input and
//!   [`MAX_OBJECT_BYTES`]; an array's shape against its data and [`MAX_ARRAY_ELEMENTS`], with
//!   checked products;
//! - shared references cannot multiply the result beyond about twice the input's length.

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::rc::Rc;

/// Highest memo id plus one (protocol 0 `PUT`, `BINPUT`, `LONG_BINPUT`, `MEMOIZE`). Why this
/// value: a recorded file memoises one numpy scalar per taxel, 1670 images × 3948 taxels ≈ 6.6
/// million ids for the largest file (plus a few per frame); 2^25 ≈ 33.5 million leaves five
/// times that, and the memo's table stays under 1.4 GB even when a pickle uses every id.
/// Raise it (here) only for files with more memoised objects.
pub const MAX_MEMO_ENTRIES: usize = 1 << 25;

/// Memo ids one pickle may leave unused in total. Picklers number the memo densely (CPython:
/// `len(memo)`, cPickle from 1, pure-Python `pickle` skips one id for its keep-alive list), so
/// a new id is the next one or a few above; a hostile pickle that writes ids 4096, 8192, … would
/// otherwise make the memo table grow by thousands of slots per 5-byte opcode.
pub const MAX_MEMO_SKIPPED_IDS: u64 = 256;

/// Deepest nesting of lists, tuples and dicts (a container of scalars is depth 1). The recorded
/// files nest 3 deep (dict → list of images → list of scalars), an array's state tuple 2; CPython
/// itself cannot pickle beyond its recursion limit (1000). 200 keeps every recursive walk here
/// (conversion, key hashing, dropping) far inside the smallest thread stack (2 MiB).
pub const MAX_NESTING: usize = 200;

/// Objects on the unpickler's stack and MARK frames together. Picklers keep it small (protocol 0
/// appends item by item, protocols 1+ in batches of 1000); the bound keeps a run of 1-byte `DUP`
/// or `MARK` opcodes from costing 40 bytes of memory per input byte. A single tuple of more
/// than a million items is refused.
pub const MAX_STACK_OBJECTS: usize = 1 << 20;

/// Largest dict key, in bytes of text plus one per atom. The recorded files' keys are names of at
/// most 23 characters; the bound keeps hashing a key cheap whatever the pickle shares.
pub const MAX_KEY_BYTES: usize = 256;

/// Largest declared length of one string, bytes object or long integer. The largest object of a
/// recorded file is an array's raw data (3948 × 8 bytes); a file re-saved with all of a
/// participant's images as one float64 array would hold 1670 × 3948 × 8 ≈ 53 MB. 1 GiB leaves
/// twenty times that.
pub const MAX_OBJECT_BYTES: usize = 1 << 30;

/// Most elements of one numpy array (the product of its shape, checked): 2^28, a 2 GiB float64
/// array, forty times the largest array a re-saved recorded file could hold.
pub const MAX_ARRAY_ELEMENTS: usize = 1 << 28;

/// Most dimensions of one numpy array (numpy's own limit was 32 until numpy 2).
pub const MAX_ARRAY_DIMS: usize = 32;

/// Errors of the pickle reader; every variant carries the byte offset of the opcode.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PickleError {
    #[error("byte {pos}: the data ends inside {what} (truncated file?)")]
    Truncated { pos: usize, what: String },
    #[error("byte {pos}: opcode {opcode} is refused: {why}")]
    Refused {
        pos: usize,
        opcode: String,
        why: String,
    },
    #[error("byte {pos}: global `{module}.{name}` is refused (only numpy's array/scalar/dtype reconstruction hooks and `_codecs.encode` are allowed)")]
    Global {
        pos: usize,
        module: String,
        name: String,
    },
    #[error("byte {pos}: opcode {opcode}: {msg}")]
    Malformed {
        pos: usize,
        opcode: String,
        msg: String,
    },
    /// A documented limit (`limit` names the `pub const` of this module) was exceeded.
    #[error("byte {pos}: opcode {opcode}: {what} exceeds the limit {limit} = {max} ({why})")]
    Limit {
        pos: usize,
        opcode: String,
        what: String,
        limit: &'static str,
        max: u64,
        why: String,
    },
}

/// Kind of a numpy dtype that this reader rebuilds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Bool,
    Int,
    UInt,
    Float,
}

/// A numpy dtype: kind, item size in bytes and byte order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DType {
    pub kind: Kind,
    pub size: usize,
    pub big_endian: bool,
}

impl DType {
    /// Parse a numpy type string such as `f8`, `<f4`, `i8`, `u1`, `b1`.
    fn parse(descr: &str) -> Result<Self, String> {
        let (big_endian, rest) = match descr.as_bytes().first() {
            Some(b'>') => (true, &descr[1..]),
            Some(b'<' | b'=' | b'|') => (false, &descr[1..]),
            _ => (false, descr),
        };
        let mut chars = rest.chars();
        let kind = match chars.next() {
            Some('f') => Kind::Float,
            Some('i') => Kind::Int,
            Some('u') => Kind::UInt,
            Some('b') => Kind::Bool,
            _ => {
                return Err(format!(
                    "dtype `{descr}` is not supported (only bool, int, uint and float)"
                ))
            }
        };
        let size: usize = chars
            .as_str()
            .parse()
            .map_err(|_| format!("dtype `{descr}` has no item size"))?;
        let ok = match kind {
            Kind::Float => matches!(size, 4 | 8),
            Kind::Int | Kind::UInt => matches!(size, 1 | 2 | 4 | 8),
            Kind::Bool => size == 1,
        };
        if !ok {
            return Err(format!("dtype `{descr}` is not supported (floats of 4 or 8 bytes, ints of 1–8 bytes, bool)"));
        }
        Ok(Self {
            kind,
            size,
            big_endian,
        })
    }

    pub fn name(&self) -> String {
        let k = match self.kind {
            Kind::Bool => 'b',
            Kind::Int => 'i',
            Kind::UInt => 'u',
            Kind::Float => 'f',
        };
        format!(
            "{}{k}{}",
            if self.big_endian { '>' } else { '<' },
            self.size
        )
    }

    fn word(&self, b: &[u8]) -> u64 {
        let mut w = [0u8; 8];
        if self.big_endian {
            w[8 - b.len()..].copy_from_slice(b);
            u64::from_be_bytes(w)
        } else {
            w[..b.len()].copy_from_slice(b);
            u64::from_le_bytes(w)
        }
    }

    /// Decode one item of `self.size` bytes.
    fn decode(&self, b: &[u8]) -> ScalarValue {
        let w = self.word(b);
        let bits = 8 * self.size as u32;
        match self.kind {
            Kind::Bool => ScalarValue::Bool(w != 0),
            Kind::UInt => ScalarValue::UInt(w),
            Kind::Int => ScalarValue::Int(((w << (64 - bits)) as i64) >> (64 - bits)),
            Kind::Float if self.size == 4 => ScalarValue::Float(f32::from_bits(w as u32) as f64),
            Kind::Float => ScalarValue::Float(f64::from_bits(w)),
        }
    }
}

/// One numpy scalar value (float32 is widened to f64 exactly).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScalarValue {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
}

impl ScalarValue {
    pub fn as_f64(self) -> f64 {
        match self {
            Self::Bool(b) => b as u8 as f64,
            Self::Int(i) => i as f64,
            Self::UInt(u) => u as f64,
            Self::Float(f) => f,
        }
    }
}

/// A numpy scalar (`numpy.float64(…)` and friends).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NdScalar {
    pub dtype: DType,
    pub value: ScalarValue,
}

/// A numpy array, in row-major (C) order whatever order it was stored in.
#[derive(Clone, Debug, PartialEq)]
pub struct NdArray {
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub data: Vec<ScalarValue>,
}

impl NdArray {
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn to_f64(&self) -> Vec<f64> {
        self.data.iter().map(|v| v.as_f64()).collect()
    }
}

/// A rebuilt Python value.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    /// A Python 3 `str` / Python 2 `unicode`.
    Str(String),
    /// A Python 2 `str` / Python 3 `bytes`.
    Bytes(Vec<u8>),
    List(Vec<Value>),
    Tuple(Vec<Value>),
    /// Insertion order kept.
    Dict(Vec<(Value, Value)>),
    /// Boxed, so that a `Value` stays small (a recorded file holds millions of scalars).
    Array(Box<NdArray>),
    Scalar(NdScalar),
    DType(DType),
}

impl Value {
    /// A short name of the Python type, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            Self::None => "None",
            Self::Bool(_) => "bool",
            Self::Int(_) => "int",
            Self::Float(_) => "float",
            Self::Str(_) => "str",
            Self::Bytes(_) => "bytes",
            Self::List(_) => "list",
            Self::Tuple(_) => "tuple",
            Self::Dict(_) => "dict",
            Self::Array(_) => "numpy array",
            Self::Scalar(_) => "numpy scalar",
            Self::DType(_) => "numpy dtype",
        }
    }
    /// A number: int, float, bool or a numpy scalar.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Self::Bool(b) => Some(*b as u8 as f64),
            Self::Int(i) => Some(*i as f64),
            Self::Float(f) => Some(*f),
            Self::Scalar(s) => Some(s.value.as_f64()),
            _ => None,
        }
    }
    /// A string: `str`, or `bytes` read as latin-1 (Python 2 `str` keys).
    pub fn as_str(&self) -> Option<String> {
        match self {
            Self::Str(s) => Some(s.clone()),
            Self::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
            _ => None,
        }
    }
    /// The value under string key `key` of a dict (`str` or Python 2 `str` keys).
    pub fn get(&self, key: &str) -> Option<&Value> {
        match self {
            Self::Dict(items) => items
                .iter()
                .find(|(k, _)| k.as_str().as_deref() == Some(key))
                .map(|(_, v)| v),
            _ => None,
        }
    }
}

/// Read one pickle from `data`; the whole input must be that one pickle.
pub fn from_slice(data: &[u8]) -> Result<Value, PickleError> {
    let mut m = Machine {
        data,
        pos: 0,
        stack: Vec::new(),
        metastack: Vec::new(),
        meta_items: 0,
        memo: Memo::default(),
    };
    let top = m.run()?;
    // The memo holds a second copy of every scalar: free it before building the result.
    m.memo = Memo::default();
    if m.pos != data.len() {
        return Err(PickleError::Malformed {
            pos: m.pos,
            opcode: "STOP".into(),
            msg: format!(
                "{} bytes follow the end of the pickle (more than one pickle in the file?)",
                data.len() - m.pos
            ),
        });
    }
    // Each output node needs at least one input byte unless it is shared through the memo;
    // the budget stops a pickle that multiplies shared references from exhausting memory.
    let mut budget = data.len().saturating_mul(2).saturating_add(1024);
    to_value(&top, 0, &mut budget).map_err(|msg| PickleError::Malformed {
        pos: data.len(),
        opcode: "STOP".into(),
        msg,
    })
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Global {
    Reconstruct,
    NdArrayType,
    DTypeType,
    Scalar,
    CodecsEncode,
    Bytes,
}

impl Global {
    fn lookup(module: &str, name: &str) -> Option<Self> {
        match (module, name) {
            ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => {
                Some(Self::Reconstruct)
            }
            ("numpy.core.multiarray" | "numpy._core.multiarray", "scalar") => Some(Self::Scalar),
            ("numpy", "ndarray") => Some(Self::NdArrayType),
            ("numpy", "dtype") => Some(Self::DTypeType),
            ("_codecs", "encode") => Some(Self::CodecsEncode),
            ("__builtin__" | "builtins", "bytes") => Some(Self::Bytes),
            _ => None,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Self::Reconstruct => "numpy.core.multiarray._reconstruct",
            Self::NdArrayType => "numpy.ndarray",
            Self::DTypeType => "numpy.dtype",
            Self::Scalar => "numpy.core.multiarray.scalar",
            Self::CodecsEncode => "_codecs.encode",
            Self::Bytes => "bytes",
        }
    }
}

/// The unpickler's working objects. Containers, dtypes and arrays are shared (`Rc`), because the
/// memo hands out the same object that APPEND/SETITEM/BUILD later mutate.
#[derive(Clone, Debug)]
enum Obj {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
    List(Rc<List>),
    Tuple(Rc<Tuple>),
    Dict(Rc<Dict>),
    Global(Global),
    DType(Rc<Cell<DType>>),
    /// An array made by `_reconstruct`; `None` until BUILD gives it its state.
    Array(Rc<RefCell<Option<NdArray>>>),
    Scalar(NdScalar),
}

/// A tuple and its nesting depth (exact: tuples never change).
#[derive(Debug)]
struct Tuple {
    items: Vec<Obj>,
    depth: u32,
}

/// Depth and placement of a mutable container. `placed` is set when the container is put inside
/// another object; from then on it may not change, so every depth measured is final.
#[derive(Debug)]
struct Nest {
    depth: Cell<u32>,
    placed: Cell<bool>,
}

impl Nest {
    fn new(depth: u32) -> Self {
        Self {
            depth: Cell::new(depth),
            placed: Cell::new(false),
        }
    }
}

#[derive(Debug)]
struct List {
    items: RefCell<Vec<Obj>>,
    nest: Nest,
}

/// A dict: its entries in insertion order and a hash index of their keys.
#[derive(Debug)]
struct Dict {
    map: RefCell<DictMap>,
    nest: Nest,
}

#[derive(Debug, Default)]
struct DictMap {
    entries: Vec<(Obj, Obj)>,
    index: HashMap<Key, usize>,
}

/// A dict key reduced to Python's equality: numbers compare by value (`1 == 1.0 == True`),
/// `str` and `bytes` by content, tuples element by element.
#[derive(Debug, PartialEq, Eq, Hash)]
enum Key {
    None,
    /// Every integral number (ints, bools, integral floats below 1e38).
    Int(i128),
    /// Other floats, by their bits.
    Float(u64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
    Tuple(Vec<Key>),
}

fn float_key(f: f64) -> Key {
    if f.is_finite() && f.fract() == 0.0 && f.abs() < 1e38 {
        Key::Int(f as i128)
    } else {
        Key::Float(f.to_bits())
    }
}

/// Why a key was refused.
enum KeyError {
    Unhashable(String),
    TooLarge,
}

impl Obj {
    fn type_name(&self) -> String {
        match self {
            Self::None => "None".into(),
            Self::Bool(_) => "bool".into(),
            Self::Int(_) => "int".into(),
            Self::Float(_) => "float".into(),
            Self::Str(_) => "str".into(),
            Self::Bytes(_) => "bytes".into(),
            Self::List(_) => "list".into(),
            Self::Tuple(_) => "tuple".into(),
            Self::Dict(_) => "dict".into(),
            Self::Global(g) => format!("global {}", g.name()),
            Self::DType(_) => "numpy dtype".into(),
            Self::Array(_) => "numpy array".into(),
            Self::Scalar(_) => "numpy scalar".into(),
        }
    }
    fn as_int(&self) -> Option<i64> {
        match self {
            Self::Int(i) => Some(*i),
            Self::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }
    fn as_text(&self) -> Option<String> {
        match self {
            Self::Str(s) => Some(s.to_string()),
            Self::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
            _ => None,
        }
    }
    /// Nesting depth: 0 for a scalar, 1 + the deepest item for a container.
    fn depth(&self) -> u32 {
        match self {
            Self::Tuple(t) => t.depth,
            Self::List(l) => l.nest.depth.get(),
            Self::Dict(d) => d.nest.depth.get(),
            _ => 0,
        }
    }
    /// Record that this object now lies inside another one.
    fn mark_placed(&self) {
        match self {
            Self::List(l) => l.nest.placed.set(true),
            Self::Dict(d) => d.nest.placed.set(true),
            _ => {}
        }
    }
    /// The dict key of this object; `budget` counts [`MAX_KEY_BYTES`] down.
    fn key(&self, budget: &mut usize) -> Result<Key, KeyError> {
        let cost = match self {
            Self::Str(s) => s.len() + 1,
            Self::Bytes(b) => b.len() + 1,
            _ => 1,
        };
        if *budget < cost {
            return Err(KeyError::TooLarge);
        }
        *budget -= cost;
        Ok(match self {
            Self::None => Key::None,
            Self::Bool(b) => Key::Int(*b as i128),
            Self::Int(i) => Key::Int(*i as i128),
            Self::Float(f) => float_key(*f),
            Self::Scalar(s) => match s.value {
                ScalarValue::Bool(b) => Key::Int(b as i128),
                ScalarValue::Int(i) => Key::Int(i as i128),
                ScalarValue::UInt(u) => Key::Int(u as i128),
                ScalarValue::Float(f) => float_key(f),
            },
            Self::Str(s) => Key::Str(s.clone()),
            Self::Bytes(b) => Key::Bytes(b.clone()),
            Self::Tuple(t) => Key::Tuple(
                t.items
                    .iter()
                    .map(|x| x.key(budget))
                    .collect::<Result<_, _>>()?,
            ),
            other => return Err(KeyError::Unhashable(other.type_name())),
        })
    }
}

/// The memo: ids are dense (what picklers write), so a vector indexed by id; the ids a pickle
/// skips are counted against [`MAX_MEMO_SKIPPED_IDS`].
#[derive(Default)]
struct Memo {
    slots: Vec<Option<Obj>>,
    /// Ids stored (what MEMOIZE uses as the next id, as CPython's `len(memo)`).
    count: u64,
    skipped: u64,
}

/// A memo id refused: (what, limit, max, why).
type MemoRefusal = (String, &'static str, u64, String);

impl Memo {
    fn put(&mut self, id: u64, obj: Obj) -> Result<(), MemoRefusal> {
        if id >= MAX_MEMO_ENTRIES as u64 {
            return Err((
                format!("memo id {id}"),
                "MAX_MEMO_ENTRIES",
                MAX_MEMO_ENTRIES as u64,
                "more memoised objects than any recorded file has".into(),
            ));
        }
        let next = self.slots.len() as u64;
        if id < next {
            if self.slots[id as usize].replace(obj).is_none() {
                self.count += 1;
            }
            return Ok(());
        }
        let skip = id - next;
        if self.skipped + skip > MAX_MEMO_SKIPPED_IDS {
            return Err((
                format!(
                    "memo id {id} (the next id is {next}; {} ids skipped so far, this one skips {skip})",
                    self.skipped
                ),
                "MAX_MEMO_SKIPPED_IDS",
                MAX_MEMO_SKIPPED_IDS,
                "memo ids must be dense, as every pickler writes them".into(),
            ));
        }
        self.skipped += skip;
        self.slots.resize(id as usize + 1, None);
        self.slots[id as usize] = Some(obj);
        self.count += 1;
        Ok(())
    }
    fn get(&self, id: u64) -> Option<Obj> {
        self.slots.get(usize::try_from(id).ok()?).cloned().flatten()
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Obj>,
    metastack: Vec<Vec<Obj>>,
    /// Objects and frames held by `metastack` (counted against [`MAX_STACK_OBJECTS`]).
    meta_items: usize,
    memo: Memo,
}

fn opname(op: u8) -> String {
    let n = match op {
        b'(' => "MARK",
        b'.' => "STOP",
        b'0' => "POP",
        b'1' => "POP_MARK",
        b'2' => "DUP",
        b'F' => "FLOAT",
        b'I' => "INT",
        b'J' => "BININT",
        b'K' => "BININT1",
        b'L' => "LONG",
        b'M' => "BININT2",
        b'N' => "NONE",
        b'P' => "PERSID",
        b'Q' => "BINPERSID",
        b'R' => "REDUCE",
        b'S' => "STRING",
        b'T' => "BINSTRING",
        b'U' => "SHORT_BINSTRING",
        b'V' => "UNICODE",
        b'X' => "BINUNICODE",
        b'a' => "APPEND",
        b'b' => "BUILD",
        b'c' => "GLOBAL",
        b'd' => "DICT",
        b'}' => "EMPTY_DICT",
        b'e' => "APPENDS",
        b'g' => "GET",
        b'h' => "BINGET",
        b'i' => "INST",
        b'j' => "LONG_BINGET",
        b'l' => "LIST",
        b']' => "EMPTY_LIST",
        b'o' => "OBJ",
        b'p' => "PUT",
        b'q' => "BINPUT",
        b'r' => "LONG_BINPUT",
        b's' => "SETITEM",
        b't' => "TUPLE",
        b')' => "EMPTY_TUPLE",
        b'u' => "SETITEMS",
        b'G' => "BINFLOAT",
        b'B' => "BINBYTES",
        b'C' => "SHORT_BINBYTES",
        0x80 => "PROTO",
        0x81 => "NEWOBJ",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x85 => "TUPLE1",
        0x86 => "TUPLE2",
        0x87 => "TUPLE3",
        0x88 => "NEWTRUE",
        0x89 => "NEWFALSE",
        0x8a => "LONG1",
        0x8b => "LONG4",
        0x8c => "SHORT_BINUNICODE",
        0x8d => "BINUNICODE8",
        0x8e => "BINBYTES8",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x92 => "NEWOBJ_EX",
        0x93 => "STACK_GLOBAL",
        0x94 => "MEMOIZE",
        0x95 => "FRAME",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        _ => return format!("{op:#04x} (unknown)"),
    };
    n.to_string()
}

impl<'a> Machine<'a> {
    fn truncated(&self, at: usize, op: u8) -> PickleError {
        PickleError::Truncated {
            pos: at,
            what: format!("the argument of opcode {}", opname(op)),
        }
    }
    fn bad(&self, at: usize, op: u8, msg: impl Into<String>) -> PickleError {
        PickleError::Malformed {
            pos: at,
            opcode: opname(op),
            msg: msg.into(),
        }
    }

    fn limit(
        &self,
        at: usize,
        op: u8,
        what: impl Into<String>,
        limit: &'static str,
        max: usize,
        why: impl Into<String>,
    ) -> PickleError {
        PickleError::Limit {
            pos: at,
            opcode: opname(op),
            what: what.into(),
            limit,
            max: max as u64,
            why: why.into(),
        }
    }

    fn take(&mut self, n: usize, at: usize, op: u8) -> Result<&'a [u8], PickleError> {
        if self.data.len() - self.pos < n {
            return Err(self.truncated(at, op));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    /// A protocol-0 argument: the bytes up to (not including) the next newline.
    fn line(&mut self, at: usize, op: u8) -> Result<&'a [u8], PickleError> {
        let rest = &self.data[self.pos..];
        match rest.iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                Ok(&rest[..i])
            }
            None => Err(self.truncated(at, op)),
        }
    }
    fn u8_arg(&mut self, at: usize, op: u8) -> Result<u8, PickleError> {
        Ok(self.take(1, at, op)?[0])
    }
    fn u16_arg(&mut self, at: usize, op: u8) -> Result<u16, PickleError> {
        let b = self.take(2, at, op)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32_arg(&mut self, at: usize, op: u8) -> Result<u32, PickleError> {
        let b = self.take(4, at, op)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn i32_arg(&mut self, at: usize, op: u8) -> Result<i32, PickleError> {
        Ok(self.u32_arg(at, op)? as i32)
    }
    fn u64_arg(&mut self, at: usize, op: u8) -> Result<u64, PickleError> {
        let b = self.take(8, at, op)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    /// A declared length: at most [`MAX_OBJECT_BYTES`] and what is left of the input.
    fn len_arg(&mut self, n: u64, at: usize, op: u8) -> Result<usize, PickleError> {
        if n > MAX_OBJECT_BYTES as u64 {
            return Err(self.limit(
                at,
                op,
                format!("the declared length {n} bytes"),
                "MAX_OBJECT_BYTES",
                MAX_OBJECT_BYTES,
                "no object of a recorded file comes near it",
            ));
        }
        if n > (self.data.len() - self.pos) as u64 {
            return Err(self.truncated(at, op));
        }
        Ok(n as usize)
    }

    fn pop(&mut self, at: usize, op: u8) -> Result<Obj, PickleError> {
        self.stack
            .pop()
            .ok_or_else(|| self.bad(at, op, "the stack is empty"))
    }
    fn top(&self, at: usize, op: u8) -> Result<&Obj, PickleError> {
        self.stack
            .last()
            .ok_or_else(|| self.bad(at, op, "the stack is empty"))
    }
    fn pop_mark(&mut self, at: usize, op: u8) -> Result<Vec<Obj>, PickleError> {
        let outer = self
            .metastack
            .pop()
            .ok_or_else(|| self.bad(at, op, "no MARK to pop to"))?;
        self.meta_items -= outer.len() + 1;
        Ok(std::mem::replace(&mut self.stack, outer))
    }

    /// The depth of a container of `items`, checked against [`MAX_NESTING`].
    fn depth_of(&self, at: usize, op: u8, items: &[Obj]) -> Result<u32, PickleError> {
        let d = 1 + items.iter().map(Obj::depth).max().unwrap_or(0);
        if d as usize > MAX_NESTING {
            return Err(self.limit(
                at,
                op,
                format!("objects nested {d} deep"),
                "MAX_NESTING",
                MAX_NESTING,
                "the recorded files nest 3 deep",
            ));
        }
        Ok(d)
    }
    fn new_tuple(&self, at: usize, op: u8, items: Vec<Obj>) -> Result<Obj, PickleError> {
        let depth = self.depth_of(at, op, &items)?;
        items.iter().for_each(Obj::mark_placed);
        Ok(Obj::Tuple(Rc::new(Tuple { items, depth })))
    }
    fn new_list(&self, at: usize, op: u8, items: Vec<Obj>) -> Result<Obj, PickleError> {
        let depth = self.depth_of(at, op, &items)?;
        items.iter().for_each(Obj::mark_placed);
        Ok(Obj::List(Rc::new(List {
            items: RefCell::new(items),
            nest: Nest::new(depth),
        })))
    }
    /// Before `items` go into a container: it must not lie inside another object yet (then its
    /// depth could change behind its parents' backs), and its new depth must be within limits.
    fn grow(
        &self,
        at: usize,
        op: u8,
        nest: &Nest,
        kind: &str,
        items: &[Obj],
    ) -> Result<(), PickleError> {
        if nest.placed.get() {
            return Err(self.bad(
                at,
                op,
                format!("{} to a {kind} that already lies inside another object (a reference cycle or a shared {kind} changed after use: not supported)", opname(op)),
            ));
        }
        let d = self.depth_of(at, op, items)?.max(nest.depth.get());
        nest.depth.set(d);
        items.iter().for_each(Obj::mark_placed);
        Ok(())
    }
    fn dict_set(&self, at: usize, op: u8, d: &Dict, k: Obj, v: Obj) -> Result<(), PickleError> {
        let mut budget = MAX_KEY_BYTES;
        let key = k.key(&mut budget).map_err(|e| match e {
            KeyError::Unhashable(t) => self.bad(at, op, format!("a {t} cannot be a dict key")),
            KeyError::TooLarge => self.limit(
                at,
                op,
                format!("a dict key (a {})", k.type_name()),
                "MAX_KEY_BYTES",
                MAX_KEY_BYTES,
                "the recorded files' keys are short names",
            ),
        })?;
        let mut m = d.map.borrow_mut();
        let DictMap { entries, index } = &mut *m;
        match index.entry(key) {
            std::collections::hash_map::Entry::Occupied(e) => entries[*e.get()].1 = v,
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(entries.len());
                entries.push((k, v));
            }
        }
        Ok(())
    }
    fn memo_put(&mut self, at: usize, op: u8, id: u64, obj: Obj) -> Result<(), PickleError> {
        self.memo
            .put(id, obj)
            .map_err(|(what, limit, max, why)| PickleError::Limit {
                pos: at,
                opcode: opname(op),
                what,
                limit,
                max,
                why,
            })
    }
    fn text_arg(&mut self, at: usize, op: u8) -> Result<String, PickleError> {
        let line = self.line(at, op)?;
        std::str::from_utf8(line)
            .map(str::to_string)
            .map_err(|_| self.bad(at, op, "argument is not ASCII text"))
    }

    fn run(&mut self) -> Result<Obj, PickleError> {
        loop {
            let at = self.pos;
            let Some(&op) = self.data.get(self.pos) else {
                return Err(PickleError::Truncated {
                    pos: at,
                    what: "the pickle: no STOP opcode".into(),
                });
            };
            self.pos += 1;
            // Every opcode adds at most one object or frame, so this bounds them all.
            if self.stack.len() + self.meta_items >= MAX_STACK_OBJECTS {
                return Err(self.limit(
                    at,
                    op,
                    "the objects on the stack and in MARK frames",
                    "MAX_STACK_OBJECTS",
                    MAX_STACK_OBJECTS,
                    "picklers keep the stack small",
                ));
            }
            match op {
                0x80 => {
                    let v = self.u8_arg(at, op)?;
                    if v > 4 {
                        return Err(PickleError::Refused {
                            pos: at,
                            opcode: "PROTO".into(),
                            why: format!(
                                "protocol {v} is not supported (0–4; re-save with protocol=2)"
                            ),
                        });
                    }
                }
                0x95 => {
                    // FRAME: a buffering hint of protocol 4; the opcodes inside are read as usual.
                    self.u64_arg(at, op)?;
                }
                b'.' => {
                    let top = self.pop(at, op)?;
                    if !self.stack.is_empty() || !self.metastack.is_empty() {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "{} objects and {} MARKs left on the stack",
                                self.stack.len(),
                                self.metastack.len()
                            ),
                        ));
                    }
                    return Ok(top);
                }
                b'(' => {
                    let s = std::mem::take(&mut self.stack);
                    self.meta_items += s.len() + 1;
                    self.metastack.push(s);
                }
                b'0' => {
                    if self.stack.pop().is_none() {
                        self.pop_mark(at, op)?;
                    }
                }
                b'1' => {
                    self.pop_mark(at, op)?;
                }
                b'2' => {
                    let t = self.top(at, op)?.clone();
                    self.stack.push(t);
                }
                b'N' => self.stack.push(Obj::None),
                0x88 => self.stack.push(Obj::Bool(true)),
                0x89 => self.stack.push(Obj::Bool(false)),
                b'I' => {
                    let line = self.line(at, op)?;
                    let v = match line {
                        b"00" => Obj::Bool(false),
                        b"01" => Obj::Bool(true),
                        _ => Obj::Int(parse_int(line).ok_or_else(|| {
                            self.bad(
                                at,
                                op,
                                format!(
                                    "`{}` is not a 64-bit integer",
                                    String::from_utf8_lossy(line)
                                ),
                            )
                        })?),
                    };
                    self.stack.push(v);
                }
                b'L' => {
                    let line = self.line(at, op)?;
                    let digits = line.strip_suffix(b"L").unwrap_or(line);
                    let v = parse_int(digits).ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            format!(
                                "`{}` is not a 64-bit integer",
                                String::from_utf8_lossy(line)
                            ),
                        )
                    })?;
                    self.stack.push(Obj::Int(v));
                }
                b'J' => {
                    let v = self.i32_arg(at, op)?;
                    self.stack.push(Obj::Int(v as i64));
                }
                b'K' => {
                    let v = self.u8_arg(at, op)?;
                    self.stack.push(Obj::Int(v as i64));
                }
                b'M' => {
                    let v = self.u16_arg(at, op)?;
                    self.stack.push(Obj::Int(v as i64));
                }
                0x8a | 0x8b => {
                    let n = if op == 0x8a {
                        self.u8_arg(at, op)? as i64
                    } else {
                        self.i32_arg(at, op)? as i64
                    };
                    if n < 0 {
                        return Err(self.bad(at, op, "negative byte count"));
                    }
                    let n = self.len_arg(n as u64, at, op)?;
                    let b = self.take(n, at, op)?;
                    let v = long_from_le(b).ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            format!("a {n}-byte integer does not fit in 64 bits"),
                        )
                    })?;
                    self.stack.push(Obj::Int(v));
                }
                b'F' => {
                    let line = self.line(at, op)?;
                    let v = std::str::from_utf8(line)
                        .ok()
                        .and_then(|s| s.trim().parse::<f64>().ok())
                        .ok_or_else(|| {
                            self.bad(
                                at,
                                op,
                                format!("`{}` is not a float", String::from_utf8_lossy(line)),
                            )
                        })?;
                    self.stack.push(Obj::Float(v));
                }
                b'G' => {
                    let b = self.take(8, at, op)?;
                    self.stack.push(Obj::Float(f64::from_be_bytes(
                        b.try_into().expect("8 bytes"),
                    )));
                }
                b'S' => {
                    let line = self.line(at, op)?;
                    let inner = match line {
                        [q, inner @ .., q2] if q == q2 && (*q == b'\'' || *q == b'"') => inner,
                        _ => return Err(self.bad(at, op, "the STRING argument must be quoted")),
                    };
                    let b = escape_decode(inner).map_err(|m| self.bad(at, op, m))?;
                    self.stack.push(Obj::Bytes(b.into()));
                }
                b'T' | b'U' | b'B' | b'C' | 0x8e => {
                    let n: u64 = match op {
                        b'T' => {
                            let n = self.i32_arg(at, op)?;
                            if n < 0 {
                                return Err(self.bad(at, op, "negative byte count"));
                            }
                            n as u64
                        }
                        b'B' => self.u32_arg(at, op)? as u64,
                        0x8e => self.u64_arg(at, op)?,
                        _ => self.u8_arg(at, op)? as u64,
                    };
                    let n = self.len_arg(n, at, op)?;
                    let b = self.take(n, at, op)?;
                    self.stack.push(Obj::Bytes(b.into()));
                }
                b'V' => {
                    let line = self.line(at, op)?;
                    let s = raw_unicode_escape_decode(line).map_err(|m| self.bad(at, op, m))?;
                    self.stack.push(Obj::Str(s.into()));
                }
                b'X' | 0x8c | 0x8d => {
                    let n: u64 = match op {
                        b'X' => self.u32_arg(at, op)? as u64,
                        0x8d => self.u64_arg(at, op)?,
                        _ => self.u8_arg(at, op)? as u64,
                    };
                    let n = self.len_arg(n, at, op)?;
                    let b = self.take(n, at, op)?;
                    let s =
                        std::str::from_utf8(b).map_err(|_| self.bad(at, op, "not valid UTF-8"))?;
                    self.stack.push(Obj::Str(s.into()));
                }
                b')' => {
                    let t = self.new_tuple(at, op, Vec::new())?;
                    self.stack.push(t);
                }
                b't' => {
                    let items = self.pop_mark(at, op)?;
                    let t = self.new_tuple(at, op, items)?;
                    self.stack.push(t);
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err(self.bad(at, op, format!("needs {n} objects on the stack")));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    let t = self.new_tuple(at, op, items)?;
                    self.stack.push(t);
                }
                b']' | b'l' => {
                    let items = if op == b'l' {
                        self.pop_mark(at, op)?
                    } else {
                        Vec::new()
                    };
                    let l = self.new_list(at, op, items)?;
                    self.stack.push(l);
                }
                b'}' | b'd' => {
                    let items = if op == b'd' {
                        self.pop_mark(at, op)?
                    } else {
                        Vec::new()
                    };
                    if items.len() % 2 != 0 {
                        return Err(self.bad(at, op, "odd number of items for a dict"));
                    }
                    let d = Rc::new(Dict {
                        map: RefCell::new(DictMap::default()),
                        nest: Nest::new(1),
                    });
                    self.grow(at, op, &d.nest, "dict", &items)?;
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        self.dict_set(at, op, &d, k, v)?;
                    }
                    self.stack.push(Obj::Dict(d));
                }
                b'a' => {
                    let v = self.pop(at, op)?;
                    match self.top(at, op)? {
                        Obj::List(l) => {
                            self.grow(at, op, &l.nest, "list", std::slice::from_ref(&v))?;
                            l.items.borrow_mut().push(v)
                        }
                        other => {
                            return Err(self.bad(
                                at,
                                op,
                                format!(
                                    "APPEND to a {} is not allowed (only lists)",
                                    other.type_name()
                                ),
                            ))
                        }
                    }
                }
                b'e' => {
                    let items = self.pop_mark(at, op)?;
                    match self.top(at, op)? {
                        Obj::List(l) => {
                            self.grow(at, op, &l.nest, "list", &items)?;
                            l.items.borrow_mut().extend(items)
                        }
                        other => {
                            return Err(self.bad(
                                at,
                                op,
                                format!(
                                    "APPENDS to a {} is not allowed (only lists)",
                                    other.type_name()
                                ),
                            ))
                        }
                    }
                }
                b's' => {
                    let v = self.pop(at, op)?;
                    let k = self.pop(at, op)?;
                    match self.top(at, op)? {
                        Obj::Dict(d) => {
                            let d = d.clone();
                            self.grow(at, op, &d.nest, "dict", &[k.clone(), v.clone()])?;
                            self.dict_set(at, op, &d, k, v)?
                        }
                        other => {
                            return Err(self.bad(
                                at,
                                op,
                                format!(
                                    "SETITEM on a {} is not allowed (only dicts)",
                                    other.type_name()
                                ),
                            ))
                        }
                    }
                }
                b'u' => {
                    let items = self.pop_mark(at, op)?;
                    if items.len() % 2 != 0 {
                        return Err(self.bad(at, op, "odd number of items"));
                    }
                    let d = match self.top(at, op)? {
                        Obj::Dict(d) => d.clone(),
                        other => {
                            return Err(self.bad(
                                at,
                                op,
                                format!(
                                    "SETITEMS on a {} is not allowed (only dicts)",
                                    other.type_name()
                                ),
                            ))
                        }
                    };
                    self.grow(at, op, &d.nest, "dict", &items)?;
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        self.dict_set(at, op, &d, k, v)?;
                    }
                }
                b'p' => {
                    let line = self.line(at, op)?;
                    let id = parse_int(line).filter(|i| *i >= 0).ok_or_else(|| {
                        self.bad(at, op, "memo id must be a non-negative integer")
                    })?;
                    let t = self.top(at, op)?.clone();
                    self.memo_put(at, op, id as u64, t)?;
                }
                b'q' | b'r' => {
                    let id = if op == b'q' {
                        self.u8_arg(at, op)? as u64
                    } else {
                        self.u32_arg(at, op)? as u64
                    };
                    let t = self.top(at, op)?.clone();
                    self.memo_put(at, op, id, t)?;
                }
                0x94 => {
                    let t = self.top(at, op)?.clone();
                    let id = self.memo.count;
                    self.memo_put(at, op, id, t)?;
                }
                b'g' | b'h' | b'j' => {
                    let id = match op {
                        b'g' => {
                            let line = self.line(at, op)?;
                            parse_int(line).filter(|i| *i >= 0).ok_or_else(|| {
                                self.bad(at, op, "memo id must be a non-negative integer")
                            })? as u64
                        }
                        b'h' => self.u8_arg(at, op)? as u64,
                        _ => self.u32_arg(at, op)? as u64,
                    };
                    let v = self.memo.get(id).ok_or_else(|| {
                        self.bad(at, op, format!("memo id {id} was never stored"))
                    })?;
                    self.stack.push(v);
                }
                b'c' => {
                    let module = self.text_arg(at, op)?;
                    let name = self.text_arg(at, op)?;
                    let g = Global::lookup(&module, &name).ok_or(PickleError::Global {
                        pos: at,
                        module,
                        name,
                    })?;
                    self.stack.push(Obj::Global(g));
                }
                0x93 => {
                    let name = self.pop(at, op)?;
                    let module = self.pop(at, op)?;
                    let (Obj::Str(module), Obj::Str(name)) = (module, name) else {
                        return Err(self.bad(at, op, "module and name must be strings"));
                    };
                    let g = Global::lookup(&module, &name).ok_or_else(|| PickleError::Global {
                        pos: at,
                        module: module.to_string(),
                        name: name.to_string(),
                    })?;
                    self.stack.push(Obj::Global(g));
                }
                b'R' => {
                    let args = self.pop(at, op)?;
                    let func = self.pop(at, op)?;
                    let v = self.reduce(func, args, at)?;
                    self.stack.push(v);
                }
                b'b' => {
                    let state = self.pop(at, op)?;
                    let obj = self.top(at, op)?.clone();
                    self.build(&obj, state, at)?;
                }
                b'P' | b'Q' => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "persistent ids are not supported".into(),
                    })
                }
                b'i' | b'o' | 0x81 | 0x92 => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "building instances of classes is not allowed".into(),
                    })
                }
                0x82..=0x84 => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "extension registry codes are not supported".into(),
                    })
                }
                0x8f..=0x91 => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "sets are not part of the supported subset".into(),
                    })
                }
                0x96..=0x98 => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "protocol-5 buffers are not supported".into(),
                    })
                }
                _ => {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: opname(op),
                        why: "not a pickle opcode".into(),
                    })
                }
            }
        }
    }

    fn reduce(&mut self, func: Obj, args: Obj, at: usize) -> Result<Obj, PickleError> {
        let op = b'R';
        let g = match func {
            Obj::Global(g) => g,
            other => {
                return Err(self.bad(
                    at,
                    op,
                    format!(
                        "REDUCE of a {} is not allowed (only whitelisted numpy hooks)",
                        other.type_name()
                    ),
                ))
            }
        };
        let Obj::Tuple(args) = args else {
            return Err(self.bad(
                at,
                op,
                format!(
                    "arguments of {} must be a tuple, got {}",
                    g.name(),
                    args.type_name()
                ),
            ));
        };
        let args = &args.items;
        let wrong =
            |m: &Self, what: &str| m.bad(at, op, format!("{}: arguments must be {what}", g.name()));
        match g {
            Global::Reconstruct => match &args[..] {
                [Obj::Global(Global::NdArrayType), Obj::Tuple(_), Obj::Bytes(_) | Obj::Str(_)] => {
                    Ok(Obj::Array(Rc::new(RefCell::new(None))))
                }
                _ => Err(wrong(self, "(numpy.ndarray, shape, typecode)")),
            },
            Global::DTypeType => match &args[..] {
                [descr, ..] if args.len() <= 3 => {
                    let descr = descr
                        .as_text()
                        .ok_or_else(|| wrong(self, "(type string, align, copy)"))?;
                    let d = DType::parse(&descr).map_err(|m| self.bad(at, op, m))?;
                    Ok(Obj::DType(Rc::new(Cell::new(d))))
                }
                _ => Err(wrong(self, "(type string, align, copy)")),
            },
            Global::Scalar => match &args[..] {
                [Obj::DType(d), raw] => {
                    let d = d.get();
                    let raw: &[u8] = match raw {
                        Obj::Bytes(b) => b,
                        _ => return Err(wrong(self, "(dtype, bytes)")),
                    };
                    if raw.len() != d.size {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "numpy scalar of dtype {} has {} bytes, expected {}",
                                d.name(),
                                raw.len(),
                                d.size
                            ),
                        ));
                    }
                    Ok(Obj::Scalar(NdScalar {
                        dtype: d,
                        value: d.decode(raw),
                    }))
                }
                _ => Err(wrong(self, "(dtype, bytes) of a bool/int/float dtype")),
            },
            Global::CodecsEncode => match &args[..] {
                [Obj::Str(s), Obj::Str(enc)]
                    if matches!(&**enc, "latin1" | "latin-1" | "iso-8859-1" | "iso8859-1") =>
                {
                    let b: Option<Vec<u8>> =
                        s.chars().map(|c| u8::try_from(c as u32).ok()).collect();
                    let b = b.ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            "_codecs.encode: a character above U+00FF cannot be latin-1",
                        )
                    })?;
                    Ok(Obj::Bytes(b.into()))
                }
                _ => Err(wrong(self, "(str, 'latin1')")),
            },
            Global::Bytes => match &args[..] {
                [] => Ok(Obj::Bytes(Rc::from(Vec::new()))),
                _ => Err(wrong(self, "() (only the empty bytes object)")),
            },
            Global::NdArrayType => {
                Err(self.bad(at, op, "calling numpy.ndarray directly is not allowed"))
            }
        }
    }

    fn build(&mut self, obj: &Obj, state: Obj, at: usize) -> Result<(), PickleError> {
        let op = b'b';
        match obj {
            Obj::DType(d) => {
                let Obj::Tuple(st) = &state else {
                    return Err(self.bad(at, op, "numpy dtype state must be a tuple"));
                };
                let st = &st.items;
                if !(8..=9).contains(&st.len()) || !matches!(st[0].as_int(), Some(3 | 4)) {
                    return Err(self.bad(at, op, "numpy dtype state must be (3 or 4, byteorder, None, None, None, elsize, alignment, flags[, metadata])"));
                }
                let mut dt = d.get();
                match st[1].as_text().as_deref() {
                    Some("<" | "=" | "|") => dt.big_endian = false,
                    Some(">") => dt.big_endian = true,
                    _ => {
                        return Err(self.bad(
                            at,
                            op,
                            "numpy dtype byte order must be one of < > = |",
                        ))
                    }
                }
                if !matches!((&st[2], &st[3], &st[4]), (Obj::None, Obj::None, Obj::None)) {
                    return Err(self.bad(
                        at,
                        op,
                        "structured or sub-array numpy dtypes are not supported",
                    ));
                }
                d.set(dt);
                Ok(())
            }
            Obj::Array(a) => {
                if a.borrow().is_some() {
                    return Err(self.bad(at, op, "numpy array state given twice"));
                }
                let Obj::Tuple(st) = &state else {
                    return Err(self.bad(at, op, "numpy array state must be a tuple"));
                };
                let st = &st.items;
                let st: &[Obj] = match st.len() {
                    5 if st[0].as_int() == Some(1) => &st[1..],
                    4 => &st[..],
                    _ => {
                        return Err(self.bad(
                            at,
                            op,
                            "numpy array state must be (1, shape, dtype, fortran, data)",
                        ))
                    }
                };
                let (Obj::Tuple(shape), Obj::DType(dt)) = (&st[0], &st[1]) else {
                    return Err(self.bad(
                        at,
                        op,
                        "numpy array state must be (1, shape, dtype, fortran, data)",
                    ));
                };
                let dt = dt.get();
                let fortran = st[2]
                    .as_int()
                    .ok_or_else(|| self.bad(at, op, "numpy array fortran flag must be a bool"))?
                    != 0;
                let raw: &[u8] = match &st[3] {
                    Obj::Bytes(b) => b,
                    Obj::List(_) => {
                        return Err(self.bad(at, op, "numpy object arrays are not supported"))
                    }
                    other => {
                        return Err(self.bad(
                            at,
                            op,
                            format!("numpy array data must be bytes, got {}", other.type_name()),
                        ))
                    }
                };
                if shape.items.len() > MAX_ARRAY_DIMS {
                    return Err(self.limit(
                        at,
                        op,
                        format!("a numpy array of {} dimensions", shape.items.len()),
                        "MAX_ARRAY_DIMS",
                        MAX_ARRAY_DIMS,
                        "numpy's own limit",
                    ));
                }
                let mut dims = Vec::with_capacity(shape.items.len());
                for s in shape.items.iter() {
                    match s.as_int() {
                        Some(v) if v >= 0 => dims.push(v as usize),
                        _ => {
                            return Err(self.bad(
                                at,
                                op,
                                "numpy array shape must be non-negative integers",
                            ))
                        }
                    }
                }
                // Empty whenever a dimension is 0 (as numpy), else the checked product.
                let n = if dims.contains(&0) {
                    Some(0)
                } else {
                    dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
                };
                if n.is_none_or(|n| n > MAX_ARRAY_ELEMENTS) {
                    return Err(self.limit(
                        at,
                        op,
                        format!(
                            "a numpy array of shape {:?} ({} elements)",
                            dims,
                            n.map_or("more than 2^64".into(), |n| n.to_string())
                        ),
                        "MAX_ARRAY_ELEMENTS",
                        MAX_ARRAY_ELEMENTS,
                        "the largest recorded array has 3948",
                    ));
                }
                let nbytes = n.and_then(|n| n.checked_mul(dt.size));
                if nbytes != Some(raw.len()) {
                    return Err(self.bad(
                        at,
                        op,
                        format!("numpy array of shape {:?} and dtype {} needs {} bytes, the data has {}", dims, dt.name(), nbytes.map_or("too many".into(), |b| b.to_string()), raw.len()),
                    ));
                }
                let mut data: Vec<ScalarValue> =
                    raw.chunks_exact(dt.size).map(|c| dt.decode(c)).collect();
                if fortran && dims.len() > 1 && !data.is_empty() {
                    data = fortran_to_c(&data, &dims);
                }
                *a.borrow_mut() = Some(NdArray {
                    dtype: dt,
                    shape: dims,
                    data,
                });
                Ok(())
            }
            other => Err(self.bad(
                at,
                op,
                format!(
                    "BUILD on a {} is not allowed (only numpy arrays and dtypes)",
                    other.type_name()
                ),
            )),
        }
    }
}

/// Reorder column-major data of shape `dims` into row-major.
fn fortran_to_c(data: &[ScalarValue], dims: &[usize]) -> Vec<ScalarValue> {
    let mut fstride = vec![1usize; dims.len()];
    for k in 1..dims.len() {
        fstride[k] = fstride[k - 1] * dims[k - 1];
    }
    let mut out = Vec::with_capacity(data.len());
    let mut idx = vec![0usize; dims.len()];
    for _ in 0..data.len() {
        let off: usize = idx.iter().zip(&fstride).map(|(i, s)| i * s).sum();
        out.push(data[off]);
        for k in (0..dims.len()).rev() {
            idx[k] += 1;
            if idx[k] < dims[k] {
                break;
            }
            idx[k] = 0;
        }
    }
    out
}

fn parse_int(b: &[u8]) -> Option<i64> {
    std::str::from_utf8(b).ok()?.trim().parse::<i64>().ok()
}

/// A little-endian two's-complement integer of LONG1/LONG4.
fn long_from_le(b: &[u8]) -> Option<i64> {
    if b.is_empty() {
        return Some(0);
    }
    let neg = b[b.len() - 1] & 0x80 != 0;
    let fill = if neg { 0xff } else { 0 };
    if b.len() > 8 {
        // Accept only if the extra bytes are pure sign extension.
        if b[8..].iter().any(|&x| x != fill) || ((b[7] & 0x80 != 0) != neg) {
            return None;
        }
    }
    let mut w = [fill; 8];
    let n = b.len().min(8);
    w[..n].copy_from_slice(&b[..n]);
    Some(i64::from_le_bytes(w))
}

/// Python's `codecs.escape_decode`, as protocol 0's STRING opcode uses it.
fn escape_decode(s: &[u8]) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(s.len());
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        i += 1;
        if c != b'\\' {
            out.push(c);
            continue;
        }
        let Some(&e) = s.get(i) else {
            return Err("\\ at the end of a string".into());
        };
        i += 1;
        match e {
            b'\n' => {}
            b'\\' => out.push(b'\\'),
            b'\'' => out.push(b'\''),
            b'"' => out.push(b'"'),
            b'a' => out.push(7),
            b'b' => out.push(8),
            b'f' => out.push(12),
            b'n' => out.push(b'\n'),
            b'r' => out.push(b'\r'),
            b't' => out.push(b'\t'),
            b'v' => out.push(11),
            b'0'..=b'7' => {
                let mut v = (e - b'0') as u32;
                for _ in 0..2 {
                    match s.get(i) {
                        Some(&d @ b'0'..=b'7') => {
                            v = v * 8 + (d - b'0') as u32;
                            i += 1;
                        }
                        _ => break,
                    }
                }
                out.push((v & 0xff) as u8);
            }
            b'x' => {
                let h = s
                    .get(i..i + 2)
                    .and_then(|h| std::str::from_utf8(h).ok())
                    .and_then(|h| u8::from_str_radix(h, 16).ok());
                match h {
                    Some(v) => {
                        out.push(v);
                        i += 2;
                    }
                    None => return Err(format!("invalid \\x escape at position {}", i - 2)),
                }
            }
            other => {
                out.push(b'\\');
                out.push(other);
            }
        }
    }
    Ok(out)
}

/// Python's `raw_unicode_escape` decoder, as protocol 0's UNICODE opcode uses it.
fn raw_unicode_escape_decode(s: &[u8]) -> Result<String, String> {
    let mut out = String::with_capacity(s.len());
    let mut i = 0;
    while i < s.len() {
        if s[i] != b'\\' {
            out.push(s[i] as char);
            i += 1;
            continue;
        }
        let start = i;
        while i < s.len() && s[i] == b'\\' {
            out.push('\\');
            i += 1;
        }
        if (i - start) % 2 == 0 || i >= s.len() || (s[i] != b'u' && s[i] != b'U') {
            continue;
        }
        out.pop();
        let n = if s[i] == b'u' { 4 } else { 8 };
        i += 1;
        let hex = s
            .get(i..i + n)
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u32::from_str_radix(h, 16).ok());
        let Some(cp) = hex else {
            return Err(format!(
                "truncated \\{} escape",
                if n == 4 { "uXXXX" } else { "UXXXXXXXX" }
            ));
        };
        let ch = char::from_u32(cp)
            .ok_or_else(|| format!("\\u escape {cp:#x} is not a Unicode scalar value"))?;
        out.push(ch);
        i += n;
    }
    Ok(out)
}

/// Convert to a [`Value`]. Depths are exact while parsing, so only a container that holds
/// itself can reach [`MAX_NESTING`] here; `budget` bounds the nodes made.
fn to_value(o: &Obj, depth: usize, budget: &mut usize) -> Result<Value, String> {
    if depth > MAX_NESTING {
        return Err(format!(
            "objects nested more than MAX_NESTING = {MAX_NESTING} deep (a reference cycle)"
        ));
    }
    let cost = match o {
        Obj::Array(a) => a.borrow().as_ref().map_or(1, |a| a.len() + 1),
        Obj::Str(s) => s.len() / 8 + 1,
        Obj::Bytes(b) => b.len() / 8 + 1,
        _ => 1,
    };
    if *budget < cost {
        return Err("the pickle expands to far more objects than it has bytes (shared references multiplied)".into());
    }
    *budget -= cost;
    let conv = |items: &[Obj], budget: &mut usize| -> Result<Vec<Value>, String> {
        items
            .iter()
            .map(|x| to_value(x, depth + 1, budget))
            .collect()
    };
    Ok(match o {
        Obj::None => Value::None,
        Obj::Bool(b) => Value::Bool(*b),
        Obj::Int(i) => Value::Int(*i),
        Obj::Float(f) => Value::Float(*f),
        Obj::Str(s) => Value::Str(s.to_string()),
        Obj::Bytes(b) => Value::Bytes(b.to_vec()),
        Obj::List(l) => Value::List(conv(&l.items.borrow(), budget)?),
        Obj::Tuple(t) => Value::Tuple(conv(&t.items, budget)?),
        Obj::Dict(d) => {
            let d = d.map.borrow();
            let mut out = Vec::with_capacity(d.entries.len());
            for (k, v) in d.entries.iter() {
                out.push((
                    to_value(k, depth + 1, budget)?,
                    to_value(v, depth + 1, budget)?,
                ));
            }
            Value::Dict(out)
        }
        Obj::Global(g) => {
            return Err(format!(
                "the result holds the bare global {} (never called)",
                g.name()
            ))
        }
        Obj::DType(d) => Value::DType(d.get()),
        Obj::Array(a) => match &*a.borrow() {
            Some(a) => Value::Array(Box::new(a.clone())),
            None => {
                return Err("a numpy array never received its state (REDUCE without BUILD)".into())
            }
        },
        Obj::Scalar(s) => Value::Scalar(*s),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(b: &[u8]) -> Result<Value, PickleError> {
        from_slice(b)
    }
    fn err(b: &[u8]) -> String {
        load(b).expect_err("must be refused").to_string()
    }

    // Python 2 cPickle, protocol 0, of numpy.array([1.5, -2.0]) (hand-written as cPickle does).
    const P0_ARRAY: &[u8] = b"cnumpy.core.multiarray\n_reconstruct\np0\n(cnumpy\nndarray\np1\n(I0\ntp2\nS'b'\np3\ntp4\nRp5\n(I1\n(I2\ntp6\ncnumpy\ndtype\np7\n(S'f8'\np8\nI0\nI1\ntp9\nRp10\n(I3\nS'<'\np11\nNNNI-1\nI-1\nI0\ntp12\nbI00\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\xf8?\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\xc0'\np13\ntp14\nb.";

    /// Verbatim output of Python 2.7.18 `cPickle.dumps(d)` (protocol 0) with numpy 1.16.6 for
    /// `z = np.float64(0); d = {'images': [[z, np.float64(1.5), z], [np.float64(2.0), z, z]],
    /// 'markers_xyz_m': [np.array([1.5, -2.0]), np.array([0.25, 3.0])], 'bed_angle_deg':
    /// [np.float64(0.0), np.float64(45.0)], 'joint_lengths_U_m': [1], 'x': 0.1}`: memo ids from 1,
    /// temporaries not memoised, the shared zero as a GET.
    const CPICKLE_PY2: &[u8] = b"(dp1\nS'images'\np2\n(lp3\n(lp4\ncnumpy.core.multiarray\nscalar\np5\n(cnumpy\ndtype\np6\n(S'f8'\nI0\nI1\ntRp7\n(I3\nS'<'\nNNNI-1\nI-1\nI0\ntbS'\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\x00'\ntRp8\nag5\n(g7\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\xf8?'\ntRp9\nag8\naa(lp10\ng5\n(g7\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\x00@'\ntRp11\nag8\nag8\naasS'markers_xyz_m'\np12\n(lp13\ncnumpy.core.multiarray\n_reconstruct\np14\n(cnumpy\nndarray\np15\n(I0\ntS'b'\ntRp16\n(I1\n(I2\ntg7\nI00\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\xf8?\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\xc0'\ntbag14\n(g15\n(I0\ntS'b'\ntRp17\n(I1\n(I2\ntg7\nI00\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\xd0?\\x00\\x00\\x00\\x00\\x00\\x00\\x08@'\ntbasS'joint_lengths_U_m'\np18\n(lp19\nI1\nasS'bed_angle_deg'\np20\n(lp21\ng5\n(g7\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\x00\\x00'\ntRp22\nag5\n(g7\nS'\\x00\\x00\\x00\\x00\\x00\\x80F@'\ntRp23\nasS'x'\nF0.10000000000000001\ns.";

    /// The same dict through Python 2.7.18 `cPickle.dumps(d, 1)` and `cPickle.dumps(d, 2)`.
    const CPICKLE_PY2_P1: &[u8] = b"}q\x01(U\x06imagesq\x02]q\x03(]q\x04(cnumpy.core.multiarray\nscalar\nq\x05(cnumpy\ndtype\nq\x06(U\x02f8K\x00K\x01tRq\x07(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tbU\x08\x00\x00\x00\x00\x00\x00\x00\x00tRq\x08h\x05(h\x07U\x08\x00\x00\x00\x00\x00\x00\xf8?tRq\x09h\x08e]q\n(h\x05(h\x07U\x08\x00\x00\x00\x00\x00\x00\x00@tRq\x0bh\x08h\x08eeU\x0dmarkers_xyz_mq\x0c]q\x0d(cnumpy.core.multiarray\n_reconstruct\nq\x0e(cnumpy\nndarray\nq\x0f(K\x00tU\x01btRq\x10(K\x01(K\x02th\x07I00\nU\x10\x00\x00\x00\x00\x00\x00\xf8?\x00\x00\x00\x00\x00\x00\x00\xc0tbh\x0e(h\x0f(K\x00tU\x01btRq\x11(K\x01(K\x02th\x07I00\nU\x10\x00\x00\x00\x00\x00\x00\xd0?\x00\x00\x00\x00\x00\x00\x08@tbeU\x11joint_lengths_U_mq\x12]q\x13K\x01aU\x0dbed_angle_degq\x14]q\x15(h\x05(h\x07U\x08\x00\x00\x00\x00\x00\x00\x00\x00tRq\x16h\x05(h\x07U\x08\x00\x00\x00\x00\x00\x80F@tRq\x17eU\x01xG?\xb9\x99\x99\x99\x99\x99\x9au.";
    const CPICKLE_PY2_P2: &[u8] = b"\x80\x02}q\x01(U\x06imagesq\x02]q\x03(]q\x04(cnumpy.core.multiarray\nscalar\nq\x05cnumpy\ndtype\nq\x06U\x02f8K\x00K\x01\x87Rq\x07(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tbU\x08\x00\x00\x00\x00\x00\x00\x00\x00\x86Rq\x08h\x05h\x07U\x08\x00\x00\x00\x00\x00\x00\xf8?\x86Rq\x09h\x08e]q\n(h\x05h\x07U\x08\x00\x00\x00\x00\x00\x00\x00@\x86Rq\x0bh\x08h\x08eeU\x0dmarkers_xyz_mq\x0c]q\x0d(cnumpy.core.multiarray\n_reconstruct\nq\x0ecnumpy\nndarray\nq\x0fK\x00\x85U\x01b\x87Rq\x10(K\x01K\x02\x85h\x07\x89U\x10\x00\x00\x00\x00\x00\x00\xf8?\x00\x00\x00\x00\x00\x00\x00\xc0tbh\x0eh\x0fK\x00\x85U\x01b\x87Rq\x11(K\x01K\x02\x85h\x07\x89U\x10\x00\x00\x00\x00\x00\x00\xd0?\x00\x00\x00\x00\x00\x00\x08@tbeU\x11joint_lengths_U_mq\x12]q\x13K\x01aU\x0dbed_angle_degq\x14]q\x15(h\x05h\x07U\x08\x00\x00\x00\x00\x00\x00\x00\x00\x86Rq\x16h\x05h\x07U\x08\x00\x00\x00\x00\x00\x80F@\x86Rq\x17eU\x01xG?\xb9\x99\x99\x99\x99\x99\x9au.";

    #[test]
    fn real_python2_cpickle_output() {
        for (proto, bytes) in [(0, CPICKLE_PY2), (1, CPICKLE_PY2_P1), (2, CPICKLE_PY2_P2)] {
            check_cpickle_dict(bytes).unwrap_or_else(|e| panic!("protocol {proto}: {e}"));
        }
    }

    fn check_cpickle_dict(bytes: &[u8]) -> Result<(), String> {
        let v = load(bytes).map_err(|e| e.to_string())?;
        let nums = |v: &Value| -> Vec<f64> {
            let Value::List(items) = v else {
                panic!("not a list: {v:?}")
            };
            items.iter().map(|x| x.as_f64().unwrap()).collect()
        };
        let Value::List(images) = v.get("images").unwrap() else {
            panic!()
        };
        assert_eq!(nums(&images[0]), vec![0.0, 1.5, 0.0]);
        assert_eq!(nums(&images[1]), vec![2.0, 0.0, 0.0]);
        let Value::List(markers) = v.get("markers_xyz_m").unwrap() else {
            panic!()
        };
        let arrays: Vec<Vec<f64>> = markers
            .iter()
            .map(|m| match m {
                Value::Array(a) => {
                    assert_eq!(a.shape, vec![2]);
                    a.to_f64()
                }
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(arrays, vec![vec![1.5, -2.0], vec![0.25, 3.0]]);
        assert_eq!(nums(v.get("bed_angle_deg").unwrap()), vec![0.0, 45.0]);
        assert_eq!(
            v.get("joint_lengths_U_m"),
            Some(&Value::List(vec![Value::Int(1)]))
        );
        assert_eq!(v.get("x"), Some(&Value::Float(0.1)));
        // Cut anywhere, it is refused as truncated (or malformed), never accepted.
        for cut in (1..bytes.len()).step_by(7) {
            assert!(
                load(&bytes[..cut]).is_err(),
                "accepted a pickle cut at byte {cut}"
            );
        }
        Ok(())
    }

    #[test]
    fn protocol0_scalars_and_containers() {
        assert_eq!(load(b"N.").unwrap(), Value::None);
        assert_eq!(load(b"I42\n.").unwrap(), Value::Int(42));
        assert_eq!(load(b"I-7\n.").unwrap(), Value::Int(-7));
        assert_eq!(load(b"I01\n.").unwrap(), Value::Bool(true));
        assert_eq!(load(b"I00\n.").unwrap(), Value::Bool(false));
        assert_eq!(load(b"L12345678901L\n.").unwrap(), Value::Int(12345678901));
        assert_eq!(load(b"F0.1\n.").unwrap(), Value::Float(0.1));
        assert_eq!(
            load(b"S'a\\'b\\x00\\n'\np0\n.").unwrap(),
            Value::Bytes(b"a'b\0\n".to_vec())
        );
        assert_eq!(
            load(b"S\"it's\"\n.").unwrap(),
            Value::Bytes(b"it's".to_vec())
        );
        assert_eq!(
            load(b"S'\\101\\7'\n.").unwrap(),
            Value::Bytes(b"A\x07".to_vec())
        );
        assert_eq!(
            load(b"Vcaf\xe9 \\u20ac\n.").unwrap(),
            Value::Str("café €".into())
        );
        assert_eq!(
            load(b"V\\\\u0041\n.").unwrap(),
            Value::Str("\\\\u0041".into())
        );
        assert_eq!(
            load(b"(lp0\nI1\naI2\na.").unwrap(),
            Value::List(vec![Value::Int(1), Value::Int(2)])
        );
        assert_eq!(
            load(b"(I1\nS'x'\ntp0\n.").unwrap(),
            Value::Tuple(vec![Value::Int(1), Value::Bytes(b"x".to_vec())])
        );
        assert_eq!(load(b"(t.").unwrap(), Value::Tuple(vec![]));
        let d = load(b"(dp0\nS'k'\np1\nF2.5\nsS'k'\np2\nF3.5\ns.").unwrap();
        assert_eq!(
            d,
            Value::Dict(vec![(Value::Bytes(b"k".to_vec()), Value::Float(3.5))]),
            "a repeated key replaces"
        );
        assert_eq!(d.get("k"), Some(&Value::Float(3.5)));
        assert_eq!(
            load(b"(I1\nI2\nd.").unwrap(),
            Value::Dict(vec![(Value::Int(1), Value::Int(2))])
        );
    }

    #[test]
    fn protocol0_memo_shares_mutated_objects() {
        // A list is PUT before it is filled; a GET afterwards must see the items.
        let v = load(b"(lp0\n(lp1\nI5\naag1\na.").unwrap();
        let inner = Value::List(vec![Value::Int(5)]);
        assert_eq!(v, Value::List(vec![inner.clone(), inner]));
        assert!(err(b"g3\n.").contains("memo id 3 was never stored"));
    }

    #[test]
    fn stack_ops_pop_dup_popmark() {
        assert_eq!(load(b"I1\nI2\n0.").unwrap(), Value::Int(1));
        assert_eq!(load(b"I1\n(I2\nI3\n1.").unwrap(), Value::Int(1));
        assert_eq!(
            load(b"I3\n2\x86.").unwrap(),
            Value::Tuple(vec![Value::Int(3), Value::Int(3)])
        );
        assert!(err(b"I1\nI2\n.").contains("left on the stack"));
    }

    #[test]
    fn numpy_array_protocol0() {
        let Value::Array(a) = load(P0_ARRAY).unwrap() else {
            panic!("not an array")
        };
        assert_eq!(a.shape, vec![2]);
        assert_eq!(
            a.dtype,
            DType {
                kind: Kind::Float,
                size: 8,
                big_endian: false
            }
        );
        assert_eq!(a.to_f64(), vec![1.5, -2.0]);
    }

    #[test]
    fn numpy_array_float32_int_fortran_bigendian() {
        // 2×2 int16, big-endian, Fortran order: memory [1, 3, 2, 4] is [[1, 2], [3, 4]].
        let p = b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR(I1\n(I2\nI2\ntcnumpy\ndtype\n(S'i2'\nI0\nI1\ntR(I3\nS'>'\nNNNI-1\nI-1\nI0\ntbI01\nS'\\x00\\x01\\x00\\x03\\x00\\x02\\x00\\x04'\ntb.";
        let Value::Array(a) = load(p).unwrap() else {
            panic!()
        };
        assert_eq!(a.shape, vec![2, 2]);
        assert_eq!(a.to_f64(), vec![1.0, 2.0, 3.0, 4.0]);
        // float32 [0.25] and uint8 [200] through the 4-tuple (version-less) state.
        let p = b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR((I1\ntcnumpy\ndtype\n(S'f4'\nI0\nI1\ntR(I3\nS'<'\nNNNI-1\nI-1\nI0\ntbI00\nS'\\x00\\x00\\x80>'\ntb.";
        let Value::Array(a) = load(p).unwrap() else {
            panic!()
        };
        assert_eq!(a.to_f64(), vec![0.25]);
        let p = b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR(I1\n(I1\ntcnumpy\ndtype\n(S'u1'\nI0\nI1\ntR(I3\nS'|'\nNNNI-1\nI-1\nI0\ntbI00\nS'\\xc8'\ntb.";
        let Value::Array(a) = load(p).unwrap() else {
            panic!()
        };
        assert_eq!(a.data, vec![ScalarValue::UInt(200)]);
        // int8 -3
        let p = b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR(I1\n(I1\ntcnumpy\ndtype\n(S'i1'\nI0\nI1\ntR(I3\nS'|'\nNNNI-1\nI-1\nI0\ntbI00\nS'\\xfd'\ntb.";
        let Value::Array(a) = load(p).unwrap() else {
            panic!()
        };
        assert_eq!(a.data, vec![ScalarValue::Int(-3)]);
    }

    #[test]
    fn numpy_scalar_with_memoised_dtype() {
        // Two float64 scalars sharing one dtype through the memo; the dtype is PUT before BUILD.
        let p = b"(lp0\ncnumpy.core.multiarray\nscalar\np1\n(cnumpy\ndtype\np2\n(S'f8'\np3\nI0\nI1\ntp4\nRp5\n(I3\nS'<'\np6\nNNNI-1\nI-1\nI0\ntp7\nbS'\\x00\\x00\\x00\\x00\\x00\\x00\\xf0?'\np8\ntp9\nRp10\nag1\n(g5\nS'\\x00\\x00\\x00\\x00\\x00\\x00Y@'\np11\ntp12\nRp13\na.";
        let v = load(p).unwrap();
        let Value::List(items) = &v else { panic!() };
        let xs: Vec<f64> = items.iter().map(|x| x.as_f64().unwrap()).collect();
        assert_eq!(xs, vec![1.0, 100.0]);
        assert!(matches!(
            items[0],
            Value::Scalar(NdScalar {
                dtype: DType {
                    kind: Kind::Float,
                    size: 8,
                    ..
                },
                ..
            })
        ));
    }

    #[test]
    fn python3_forms_codecs_and_numpy_core() {
        // numpy ≥ 2 names `numpy._core`, and Python 3 writes bytes via `_codecs.encode(str, 'latin1')`.
        let p = b"cnumpy._core.multiarray\nscalar\np0\n(cnumpy\ndtype\np1\n(Vf8\np2\nI00\nI01\ntp3\nRp4\n(I3\nV<\np5\nNNNI-1\nI-1\nI0\ntp6\nbc_codecs\nencode\np7\n(V\\u0000\\u0000\\u0000\\u0000\\u0000\\u0000\x04@\np8\nVlatin1\np9\ntp10\nRp11\ntp12\nRp13\n.";
        assert_eq!(load(p).unwrap().as_f64(), Some(2.5));
        assert_eq!(
            load(b"c__builtin__\nbytes\n)R.").unwrap(),
            Value::Bytes(vec![])
        );
        assert!(err(b"c_codecs\nencode\n(Vx\nVutf-8\ntR.").contains("(str, 'latin1')"));
    }

    #[test]
    fn protocol2_binary_opcodes() {
        // pickle.dumps({'a': [1, 300, 70000, -1, True, None, 1.5, b'xy', 'é', (1, 2, 3)], 2**40: ()}, protocol=2)
        // reconstructed opcode by opcode.
        let mut p: Vec<u8> = vec![
            0x80, 2, b'}', b'q', 0, b'(', b'X', 1, 0, 0, 0, b'a', b'q', 1, b']', b'q', 2, b'(',
        ];
        p.extend([
            b'K', 1, b'M', 0x2c, 0x01, b'J', 0x70, 0x11, 0x01, 0x00, b'J', 0xff, 0xff, 0xff, 0xff,
            0x88, b'N',
        ]);
        p.push(b'G');
        p.extend(1.5f64.to_be_bytes());
        p.extend([
            b'U', 2, b'x', b'y', b'X', 2, 0, 0, 0, 0xc3, 0xa9, b'K', 1, b'K', 2, b'K', 3, 0x87,
            b'q', 3, b'e',
        ]);
        p.extend([0x8a, 6, 0, 0, 0, 0, 0, 1, b')', b'u', b'.']);
        let v = load(&p).unwrap();
        let a = v.get("a").unwrap();
        let Value::List(items) = a else { panic!() };
        assert_eq!(items.len(), 10);
        assert_eq!(items[1], Value::Int(300));
        assert_eq!(items[2], Value::Int(70000));
        assert_eq!(items[3], Value::Int(-1));
        assert_eq!(items[4], Value::Bool(true));
        assert_eq!(items[6], Value::Float(1.5));
        assert_eq!(items[7], Value::Bytes(b"xy".to_vec()));
        assert_eq!(items[8], Value::Str("é".into()));
        assert_eq!(
            items[9],
            Value::Tuple(vec![Value::Int(1), Value::Int(2), Value::Int(3)])
        );
        let Value::Dict(d) = &v else { panic!() };
        assert_eq!(d[1].0, Value::Int(1 << 40));
        // BINGET / LONG_BINGET / LONG_BINPUT, TUPLE1/2, NEWFALSE, BINSTRING, LONG4
        let mut p: Vec<u8> = vec![
            0x80, 2, b'K', 7, b'r', 9, 0, 0, 0, 0x85, b'j', 9, 0, 0, 0, 0x89, 0x86,
        ];
        p.extend([
            b'T', 1, 0, 0, 0, b'z', 0x8b, 1, 0, 0, 0, 0xfe, 0x86, 0x86, 0x86, b'.',
        ]);
        let v = load(&p).unwrap();
        let t = |x: Vec<Value>| Value::Tuple(x);
        assert_eq!(
            v,
            t(vec![
                t(vec![Value::Int(7)]),
                t(vec![
                    t(vec![Value::Int(7), Value::Bool(false)]),
                    t(vec![Value::Bytes(b"z".to_vec()), Value::Int(-2)])
                ])
            ])
        );
    }

    #[test]
    fn protocol4_framing_stack_global_memoize() {
        // ('abc', b'q', 'abc') with the str memoised (MEMOIZE) and fetched back (BINGET), in a FRAME.
        let mut p: Vec<u8> = vec![0x80, 4, 0x95];
        p.extend(12u64.to_le_bytes());
        p.extend([
            0x8c, 3, b'a', b'b', b'c', 0x94, b'C', 1, b'q', b'h', 0, 0x87, b'.',
        ]);
        let abc = Value::Str("abc".into());
        assert_eq!(
            load(&p).unwrap(),
            Value::Tuple(vec![abc.clone(), Value::Bytes(b"q".to_vec()), abc])
        );
        // STACK_GLOBAL of a whitelisted name.
        let mut p: Vec<u8> = vec![0x80, 4, 0x8c, 8];
        p.extend(b"builtins");
        p.extend([0x8c, 5]);
        p.extend(b"bytes");
        p.extend([0x93, b')', b'R', b'.']);
        assert_eq!(load(&p).unwrap(), Value::Bytes(vec![]));
    }

    #[test]
    fn refuses_forbidden_globals_and_opcodes() {
        let e = err(b"cos\nsystem\n(S'echo hi'\ntR.");
        assert!(e.contains("`os.system`") && e.contains("byte 0"), "{e}");
        // Python 2's generic object reconstructor (what protocols 0-1 use for plain classes).
        assert!(
            err(b"ccopy_reg\n_reconstructor\n(c__main__\nX\nc__builtin__\nobject\nNtR.")
                .contains("`copy_reg._reconstructor`")
        );
        assert!(err(b"ccopyreg\n_reconstructor\n.").contains("`copyreg._reconstructor`"));
        let e = err(b"c__builtin__\neval\n(S'1'\ntR.");
        assert!(e.contains("__builtin__.eval"), "{e}");
        let mut p = vec![0x80, 4];
        p.extend([
            0x8c, 2, b'o', b's', 0x8c, 6, b's', b'y', b's', b't', b'e', b'm', 0x93, b'.',
        ]);
        assert!(err(&p).contains("`os.system`"));
        assert!(err(b"(S'x'\nios\nsystem\n.").contains("INST"));
        assert!(err(b"(cnumpy\nndarray\no.").contains("OBJ"));
        assert!(err(&[
            0x80, 2, b'c', b'n', b'u', b'm', b'p', b'y', b'\n', b'n', b'd', b'a', b'r', b'r', b'a',
            b'y', b'\n', b')', 0x81, b'.'
        ])
        .contains("NEWOBJ"));
        assert!(err(b"P1\n.").contains("PERSID"));
        assert!(err(&[0x80, 2, 0x82, 1, b'.']).contains("EXT1"));
        assert!(err(&[0x80, 5, b'N', b'.']).contains("protocol 5"));
        assert!(err(&[0x80, 4, 0x8f, b'.']).contains("EMPTY_SET"));
        assert!(err(&[0x80, 5]).contains("protocol 5"));
        assert!(err(b"Z.").contains("0x5a (unknown)"));
    }

    #[test]
    fn refuses_reduce_and_build_outside_the_whitelist() {
        // REDUCE of something that is not a whitelisted global.
        assert!(err(b"(lp0\n(tR.").contains("REDUCE of a list"));
        // BUILD on a plain dict.
        assert!(err(b"(dp0\n(dp1\nb.").contains("BUILD on a dict"));
        // _reconstruct of a class that is not numpy.ndarray.
        assert!(
            err(b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\ndtype\n(I0\ntS'b'\ntR.")
                .contains("numpy.ndarray")
        );
        // calling numpy.ndarray directly.
        assert!(err(b"cnumpy\nndarray\n(I0\ntR.").contains("numpy.ndarray directly"));
        // object and structured dtypes.
        assert!(err(b"cnumpy\ndtype\n(S'O8'\nI0\nI1\ntR.").contains("not supported"));
        let p = b"cnumpy\ndtype\n(S'f8'\nI0\nI1\ntR(I3\nS'<'\nN(S'a'\ntNI-1\nI-1\nI0\ntb.";
        assert!(err(p).contains("structured"));
        // an array whose data length does not match its shape.
        let p = b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR(I1\n(I3\ntcnumpy\ndtype\n(S'f8'\nI0\nI1\ntR(I3\nS'<'\nNNNI-1\nI-1\nI0\ntbI00\nS'\\x00\\x00\\x00\\x00\\x00\\x00\\xf8?'\ntb.";
        assert!(err(p).contains("needs 24 bytes, the data has 8"));
        // an array that never gets its state.
        assert!(
            err(b"cnumpy.core.multiarray\n_reconstruct\n(cnumpy\nndarray\n(I0\ntS'b'\ntR.")
                .contains("never received its state")
        );
        // a scalar of the wrong byte length.
        assert!(err(
            b"cnumpy.core.multiarray\nscalar\n(cnumpy\ndtype\n(S'f8'\nI0\nI1\ntRS'ab'\ntR."
        )
        .contains("has 2 bytes, expected 8"));
        // APPEND to a tuple, SETITEM on a list, a list as a dict key.
        assert!(err(b"(tI1\na.").contains("APPEND to a tuple"));
        assert!(err(b"(lI1\nI2\ns.").contains("SETITEM on a list"));
        assert!(err(b"(d(lI1\ns.").contains("cannot be a dict key"));
    }

    #[test]
    fn truncated_and_malformed_input() {
        let cut = &P0_ARRAY[..P0_ARRAY.len() / 2];
        assert!(
            matches!(load(cut), Err(PickleError::Truncated { .. })),
            "{:?}",
            load(cut)
        );
        assert!(matches!(load(b""), Err(PickleError::Truncated { .. })));
        assert!(matches!(load(b"I12"), Err(PickleError::Truncated { .. })));
        assert!(matches!(
            load(&[b'T', 0xff, 0, 0, 0, b'a']),
            Err(PickleError::Truncated { .. })
        ));
        assert!(matches!(
            load(&[b'X', 0xff, 0xff, 0xff, 0x3f]),
            Err(PickleError::Truncated { .. })
        ));
        // A declared 2 GiB string: over MAX_OBJECT_BYTES before the input is even looked at.
        assert!(matches!(
            load(&[b'X', 0xff, 0xff, 0xff, 0x7f]),
            Err(PickleError::Limit {
                limit: "MAX_OBJECT_BYTES",
                ..
            })
        ));
        assert!(err(b"Sabc\n.").contains("quoted"));
        assert!(err(b"S'\\x4'\n.").contains("\\x escape"));
        assert!(err(b"Iabc\n.").contains("not a 64-bit integer"));
        assert!(err(b"I99999999999999999999\n.").contains("not a 64-bit integer"));
        assert!(err(b"Fxyz\n.").contains("not a float"));
        assert!(err(b"t.").contains("no MARK"));
        assert!(err(b"a.").contains("stack is empty"));
        assert!(err(b"N.N.").contains("follow the end of the pickle"));
        assert!(err(b"V\\u12\n.").contains("truncated"));
        assert!(err(b"V\\ud800\n.").contains("Unicode scalar"));
    }

    #[test]
    fn shared_references_cannot_explode() {
        // A list appended to itself 20 times by reference: 2^20 nodes from ~100 bytes.
        let mut p = b"(lp0\nI1\na0".to_vec();
        for i in 0..20 {
            p.extend(format!("(lp{}\ng{}\nag{}\na0", i + 1, i, i).as_bytes());
        }
        p.extend(b"g20\n.");
        assert!(err(&p).contains("expands to far more objects"));
        // A list that contains itself.
        assert!(err(b"(lp0\ng0\na.").contains("nested more than"));
    }

    fn limit_of(b: &[u8]) -> (&'static str, usize) {
        match load(b) {
            Err(PickleError::Limit { limit, pos, .. }) => (limit, pos),
            other => panic!("expected a limit, got {other:?}"),
        }
    }

    #[test]
    fn memo_ids_must_be_dense() {
        // cPickle's ids from 1, pure-Python's one skipped id: fine.
        assert_eq!(
            load(b"(lp1\nI5\na0g1\n.").unwrap(),
            Value::List(vec![Value::Int(5)])
        );
        let mut p = vec![0x80, 2, b'N'];
        for k in 1..10u32 {
            p.push(b'r');
            p.extend((k * 4096).to_le_bytes());
        }
        p.push(b'.');
        assert_eq!(limit_of(&p), ("MAX_MEMO_SKIPPED_IDS", 3));
        // Skips add up over a pickle.
        let mut p = vec![0x80, 2, b'N'];
        for k in 0..10u32 {
            p.push(b'r');
            p.extend((k * 100).to_le_bytes());
        }
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_MEMO_SKIPPED_IDS");
        let mut p = vec![0x80, 2, b'N', b'r'];
        p.extend((MAX_MEMO_ENTRIES as u32).to_le_bytes());
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_MEMO_ENTRIES");
        assert!(err(b"I1\np99999999999\n.").contains("MAX_MEMO_ENTRIES"));
        // An id may be stored again (Python allows it), and a GET of a gap is refused.
        assert_eq!(load(b"I1\np0\n0I2\np0\n0g0\n.").unwrap(), Value::Int(2));
        assert!(err(b"I1\np2\n0g1\n.").contains("memo id 1 was never stored"));
    }

    #[test]
    fn nesting_is_bounded_while_parsing() {
        let deep = |n: usize| {
            let mut p = vec![0x80, 2, b')'];
            p.extend(std::iter::repeat_n(0x85u8, n));
            p.push(b'.');
            p
        };
        // MAX_NESTING levels are fine, one more is refused at its opcode.
        assert!(load(&deep(MAX_NESTING - 1)).is_ok());
        assert_eq!(
            limit_of(&deep(MAX_NESTING)),
            ("MAX_NESTING", 2 + MAX_NESTING)
        );
        // Millions of levels: refused early, nothing deep is ever built or dropped.
        assert_eq!(limit_of(&deep(3_000_000)).0, "MAX_NESTING");
        // Lists through MARK … LIST, and through APPEND.
        let mut p = vec![b'('; 1000];
        p.push(b']');
        p.extend(vec![b'l'; 1000]);
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_NESTING");
        let mut p = b"]".repeat(1000);
        p.extend(b"a".repeat(999));
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_NESTING");
        // A list may not change once inside another (else the depths measured go stale).
        let e = err(b"(lp0\n(lp1\nag1\nI1\na.");
        assert!(e.contains("already lies inside another object"), "{e}");
        let e = err(b"(dp0\nS'k'\n(lp1\nsg1\nI1\na.");
        assert!(e.contains("already lies inside another object"), "{e}");
        // A shared list that is complete before it is used twice is fine.
        let v = load(b"(lp0\n(lp1\nI7\naag1\na.").unwrap();
        let inner = Value::List(vec![Value::Int(7)]);
        assert_eq!(v, Value::List(vec![inner.clone(), inner]));
    }

    #[test]
    fn stack_objects_are_bounded() {
        let mut p = vec![b'N'];
        p.extend(vec![b'2'; MAX_STACK_OBJECTS + 10]);
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_STACK_OBJECTS");
        let mut p = vec![b'('; MAX_STACK_OBJECTS + 10];
        p.push(b'.');
        assert_eq!(limit_of(&p).0, "MAX_STACK_OBJECTS");
    }

    #[test]
    fn dict_keys_hash_like_python() {
        // 1, 1.0 and True are one key; 'k' and b'k' are two; tuples by content.
        let v = load(b"(I1\nI10\nF1.0\nI11\nI01\nI12\nVk\nI1\nS'k'\nI2\n(I1\nS'a'\ntI3\n(F1.0\nS'a'\ntI4\nd.")
            .unwrap();
        let Value::Dict(items) = &v else { panic!() };
        assert_eq!(items.len(), 4, "{items:?}");
        assert_eq!(
            items[0],
            (Value::Int(1), Value::Int(12)),
            "the first key kept"
        );
        assert_eq!(items[3].1, Value::Int(4));
        // 2^53 + 1 and 2.0^53 are different keys (no rounding through f64).
        let v = load(b"(I9007199254740993\nI1\nF9007199254740992.0\nI2\nd.").unwrap();
        let Value::Dict(items) = &v else { panic!() };
        assert_eq!(items.len(), 2);
        // Unhashable and oversized keys.
        assert!(err(b"(d(dI1\ns.").contains("a dict cannot be a dict key"));
        let big = format!("(dV{}\nI1\ns.", "x".repeat(MAX_KEY_BYTES));
        assert_eq!(limit_of(big.as_bytes()).0, "MAX_KEY_BYTES");
        // A tuple key that shares itself 2^40 times is cut off by the same budget.
        let mut q = vec![0x80, 2, b'K', 1, b'q', 0];
        for i in 0..40u8 {
            q.extend([b'h', i, b'h', i, 0x86, b'q', i + 1, b'0']);
        }
        q.extend([b'}', b'h', 40, b'K', 1, b's', b'.']);
        assert_eq!(limit_of(&q).0, "MAX_KEY_BYTES");
        // 200 000 distinct keys in linear time.
        let mut p = vec![0x80, 2, b'}'];
        for b in 0..200 {
            p.push(b'(');
            for i in 0..1000 {
                let k = format!("k{}", b * 1000 + i);
                p.push(b'U');
                p.push(k.len() as u8);
                p.extend(k.as_bytes());
                p.extend([b'K', 1]);
            }
            p.push(b'u');
        }
        p.push(b'.');
        let t = std::time::Instant::now();
        let Value::Dict(items) = load(&p).unwrap() else {
            panic!()
        };
        assert_eq!(items.len(), 200_000);
        assert_eq!(items[199_999].0, Value::Bytes(b"k199999".to_vec()));
        assert!(t.elapsed().as_secs() < 5, "{:?}", t.elapsed());
    }

    #[test]
    fn array_shapes_are_checked_before_allocating() {
        let array = |shape: &[u8], data: &[u8]| {
            let mut p = vec![0x80, 2];
            p.extend(b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n");
            p.extend([b'K', 0, 0x85, b'U', 1, b'b', 0x87, b'R', b'(', b'K', 1]);
            p.extend(shape);
            p.extend(b"cnumpy\ndtype\nU\x02f8K\x00K\x01\x87R");
            p.extend(b"(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb");
            p.extend([0x88, b'U', data.len() as u8]);
            p.extend(data);
            p.extend([b't', b'b', b'.']);
            p
        };
        let long1 = |v: u64| {
            let mut b = vec![0x8a, 9];
            b.extend(v.to_le_bytes());
            b.push(0);
            b
        };
        let mut shape = long1(1 << 40);
        shape.extend(long1(1 << 40));
        shape.push(0x86);
        assert_eq!(limit_of(&array(&shape, &[0; 8])).0, "MAX_ARRAY_ELEMENTS");
        let mut shape = long1(1 << 29);
        shape.push(0x85);
        assert_eq!(limit_of(&array(&shape, &[0; 8])).0, "MAX_ARRAY_ELEMENTS");
        // A zero dimension beside huge ones (Fortran order): empty, no overflowing strides.
        let mut shape = long1(1 << 40);
        shape.extend(long1(1 << 40));
        shape.extend([b'K', 0, 0x87]);
        let Value::Array(a) = load(&array(&shape, &[])).unwrap() else {
            panic!()
        };
        assert!(a.is_empty());
        let shape: Vec<u8> = std::iter::repeat_n([b'K', 1], 33).flatten().collect();
        let mut s = vec![b'('];
        s.extend(shape);
        s.push(b't');
        assert_eq!(limit_of(&array(&s, &[0; 8])).0, "MAX_ARRAY_DIMS");
    }

    #[test]
    fn long_ints() {
        assert_eq!(long_from_le(&[0xff]), Some(-1));
        assert_eq!(long_from_le(&[0x00, 0x01]), Some(256));
        assert_eq!(
            long_from_le(&[0, 0, 0, 0, 0, 0, 0, 0x80, 0xff]),
            Some(i64::MIN)
        );
        assert_eq!(long_from_le(&[0, 0, 0, 0, 0, 0, 0, 0, 1]), None);
    }
}
