//! The values the reader rebuilds: plain Python values and numpy arrays, scalars and dtypes.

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
    pub(super) fn parse(descr: &str) -> Result<Self, String> {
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
    pub(super) fn decode(&self, b: &[u8]) -> ScalarValue {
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
