//! The unpickler's working objects: the whitelisted globals, shared containers with their
//! nesting depths, dict keys, the memo, and their conversion to [`Value`]s.

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::rc::Rc;

use super::limits::{MAX_MEMO_ENTRIES, MAX_MEMO_SKIPPED_IDS, MAX_NESTING};
use super::value::{DType, NdArray, NdScalar, ScalarValue, Value};

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Global {
    Reconstruct,
    NdArrayType,
    DTypeType,
    Scalar,
    CodecsEncode,
    Bytes,
}

impl Global {
    pub(super) fn lookup(module: &str, name: &str) -> Option<Self> {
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
    pub(super) fn name(self) -> &'static str {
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
pub(super) enum Obj {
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
pub(super) struct Tuple {
    pub(super) items: Vec<Obj>,
    pub(super) depth: u32,
}

/// Depth and placement of a mutable container. `placed` is set when the container is put inside
/// another object; from then on it may not change, so every depth measured is final.
#[derive(Debug)]
pub(super) struct Nest {
    pub(super) depth: Cell<u32>,
    pub(super) placed: Cell<bool>,
}

impl Nest {
    pub(super) fn new(depth: u32) -> Self {
        Self {
            depth: Cell::new(depth),
            placed: Cell::new(false),
        }
    }
}

#[derive(Debug)]
pub(super) struct List {
    pub(super) items: RefCell<Vec<Obj>>,
    pub(super) nest: Nest,
}

/// A dict: its entries in insertion order and a hash index of their keys.
#[derive(Debug)]
pub(super) struct Dict {
    pub(super) map: RefCell<DictMap>,
    pub(super) nest: Nest,
}

#[derive(Debug, Default)]
pub(super) struct DictMap {
    pub(super) entries: Vec<(Obj, Obj)>,
    pub(super) index: HashMap<Key, usize>,
}

/// A dict key reduced to Python's equality: numbers compare by value (`1 == 1.0 == True`),
/// `str` and `bytes` by content, tuples element by element.
#[derive(Debug, PartialEq, Eq, Hash)]
pub(super) enum Key {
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
pub(super) enum KeyError {
    Unhashable(String),
    TooLarge,
}

impl Obj {
    pub(super) fn type_name(&self) -> String {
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
    pub(super) fn as_int(&self) -> Option<i64> {
        match self {
            Self::Int(i) => Some(*i),
            Self::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }
    pub(super) fn as_text(&self) -> Option<String> {
        match self {
            Self::Str(s) => Some(s.to_string()),
            Self::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
            _ => None,
        }
    }
    /// Nesting depth: 0 for a scalar, 1 + the deepest item for a container.
    pub(super) fn depth(&self) -> u32 {
        match self {
            Self::Tuple(t) => t.depth,
            Self::List(l) => l.nest.depth.get(),
            Self::Dict(d) => d.nest.depth.get(),
            _ => 0,
        }
    }
    /// Record that this object now lies inside another one.
    pub(super) fn mark_placed(&self) {
        match self {
            Self::List(l) => l.nest.placed.set(true),
            Self::Dict(d) => d.nest.placed.set(true),
            _ => {}
        }
    }
    /// The dict key of this object; `budget` counts [`MAX_KEY_BYTES`](super::MAX_KEY_BYTES) down.
    pub(super) fn key(&self, budget: &mut usize) -> Result<Key, KeyError> {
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
pub(super) struct Memo {
    slots: Vec<Option<Obj>>,
    /// Ids stored (what MEMOIZE uses as the next id, as CPython's `len(memo)`).
    pub(super) count: u64,
    skipped: u64,
}

/// A memo id refused: (what, limit, max, why).
pub(super) type MemoRefusal = (String, &'static str, u64, String);

impl Memo {
    pub(super) fn put(&mut self, id: u64, obj: Obj) -> Result<(), MemoRefusal> {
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
    pub(super) fn get(&self, id: u64) -> Option<Obj> {
        self.slots.get(usize::try_from(id).ok()?).cloned().flatten()
    }
}

/// Convert to a [`Value`]. Depths are exact while parsing, so only a container that holds
/// itself can reach [`MAX_NESTING`] here; `budget` bounds the nodes made.
pub(super) fn to_value(o: &Obj, depth: usize, budget: &mut usize) -> Result<Value, String> {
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
