//! The `.npy` header of an `.npz` member, and the element types of the arrays.
//!
//! The header parser is hand-written on purpose: no crate parses an `.npy` header with bounded
//! memory before it allocates the shape the header declares (`ndarray-npy` and `npyz` allocate
//! the declared array as they read it), and the reader must check the declared shape against
//! what it expects, with checked products and [`MAX_ARRAY_BYTES`], before anything the size of
//! the array exists. Only the small Python-literal subset that NumPy writes is accepted.

use super::zip::Npz;
use crate::data::{MAX_ARRAY_BYTES, MAX_NPY_HEADER_BYTES};
use ndarray::{Array, ArrayD, IxDyn, ShapeBuilder};

/// Element types of the arrays.
pub(super) trait Elem: Copy + Sized {
    /// Size in bytes.
    const SIZE: usize;
    /// NumPy's name, for messages.
    const NAME: &'static str;
    /// Whether `descr` is this type, and if so whether it is big-endian.
    fn accepts(descr: &str) -> Option<bool>;
    fn from_bytes(b: &[u8], big_endian: bool) -> Vec<Self>;
}

impl Elem for f32 {
    const SIZE: usize = 4;
    const NAME: &'static str = "float32 (`<f4`)";
    fn accepts(descr: &str) -> Option<bool> {
        match descr {
            "<f4" => Some(false),
            ">f4" => Some(true),
            _ => None,
        }
    }
    fn from_bytes(b: &[u8], big_endian: bool) -> Vec<Self> {
        b.chunks_exact(4)
            .map(|c| {
                let c = [c[0], c[1], c[2], c[3]];
                if big_endian {
                    f32::from_be_bytes(c)
                } else {
                    f32::from_le_bytes(c)
                }
            })
            .collect()
    }
}

impl Elem for u8 {
    const SIZE: usize = 1;
    const NAME: &'static str = "uint8 (`|u1`)";
    fn accepts(descr: &str) -> Option<bool> {
        matches!(descr, "|u1" | "<u1" | ">u1" | "=u1" | "u1").then_some(false)
    }
    fn from_bytes(b: &[u8], _: bool) -> Vec<Self> {
        b.to_vec()
    }
}

/// A `.npy` member's header.
#[derive(Debug, PartialEq)]
pub(crate) struct NpyHeader {
    pub(crate) descr: String,
    pub(crate) fortran_order: bool,
    pub(crate) shape: Vec<u64>,
    /// Bytes before the data: magic, version, length and dictionary.
    pub(crate) data_offset: usize,
}

/// Parse a `.npy` header from the first bytes of a member (at most [`MAX_NPY_HEADER_BYTES`]).
pub(crate) fn parse_npy_header(b: &[u8]) -> Result<NpyHeader, String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("not a .npy array (no NumPy magic)".into());
    }
    let (len, pre) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        2 | 3 => return Err("the .npy header is truncated".into()),
        v => return Err(format!(".npy format version {v} is not supported")),
    };
    if len > MAX_NPY_HEADER_BYTES - pre {
        return Err(format!(
            "the .npy header declares {len} bytes, more than the maximum of \
             {MAX_NPY_HEADER_BYTES} (`MAX_NPY_HEADER_BYTES`)"
        ));
    }
    let end = pre + len;
    if b.len() < end {
        return Err("the .npy header is truncated".into());
    }
    let text =
        std::str::from_utf8(&b[pre..end]).map_err(|_| "the .npy header is not text".to_string())?;
    let mut p = PyLit {
        s: text.as_bytes(),
        i: 0,
    };
    let dict = p.dict()?;
    let mut descr = None;
    let mut fortran = None;
    let mut shape = None;
    for (k, v) in dict {
        match (k.as_str(), v) {
            ("descr", PyVal::Str(s)) => descr = Some(s),
            ("fortran_order", PyVal::Bool(f)) => fortran = Some(f),
            ("shape", PyVal::Tuple(t)) => shape = Some(t),
            (k, _) => return Err(format!("the .npy header has an unexpected entry `{k}`")),
        }
    }
    match (descr, fortran, shape) {
        (Some(descr), Some(fortran_order), Some(shape)) => Ok(NpyHeader {
            descr,
            fortran_order,
            shape,
            data_offset: end,
        }),
        _ => Err("the .npy header lacks descr, fortran_order or shape".into()),
    }
}

enum PyVal {
    Str(String),
    Bool(bool),
    Tuple(Vec<u64>),
}

/// The small Python literal subset of a `.npy` header: a dict of strings, booleans and tuples of
/// integers.
struct PyLit<'a> {
    s: &'a [u8],
    i: usize,
}

impl PyLit<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(|c| c.is_ascii_whitespace()) {
            self.i += 1;
        }
    }
    fn eat(&mut self, c: u8) -> bool {
        self.ws();
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            true
        } else {
            false
        }
    }
    fn err(&self, what: &str) -> String {
        format!("the .npy header does not parse ({what} at byte {})", self.i)
    }
    fn dict(&mut self) -> Result<Vec<(String, PyVal)>, String> {
        if !self.eat(b'{') {
            return Err(self.err("expected `{`"));
        }
        let mut out = Vec::new();
        loop {
            if self.eat(b'}') {
                break;
            }
            let PyVal::Str(k) = self.value()? else {
                return Err(self.err("expected a string key"));
            };
            if !self.eat(b':') {
                return Err(self.err("expected `:`"));
            }
            let v = self.value()?;
            if out.iter().any(|(x, _)| *x == k) {
                return Err(self.err("repeated key"));
            }
            out.push((k, v));
            if !self.eat(b',') {
                if self.eat(b'}') {
                    break;
                }
                return Err(self.err("expected `,` or `}`"));
            }
        }
        self.ws();
        if self.i != self.s.len() {
            return Err(self.err("text after the dictionary"));
        }
        Ok(out)
    }
    fn value(&mut self) -> Result<PyVal, String> {
        self.ws();
        let rest = &self.s[self.i..];
        match rest.first() {
            Some(&q @ (b'\'' | b'"')) => {
                let end = rest[1..]
                    .iter()
                    .position(|&c| c == q || c == b'\\')
                    .filter(|&e| rest[1 + e] == q)
                    .ok_or_else(|| self.err("unterminated string"))?;
                let s = String::from_utf8_lossy(&rest[1..1 + end]).into_owned();
                self.i += end + 2;
                Ok(PyVal::Str(s))
            }
            Some(b'(') => {
                self.i += 1;
                let mut t = Vec::new();
                loop {
                    if self.eat(b')') {
                        break;
                    }
                    t.push(self.int()?);
                    if !self.eat(b',') {
                        if self.eat(b')') {
                            break;
                        }
                        return Err(self.err("expected `,` or `)`"));
                    }
                }
                Ok(PyVal::Tuple(t))
            }
            _ if rest.starts_with(b"True") => {
                self.i += 4;
                Ok(PyVal::Bool(true))
            }
            _ if rest.starts_with(b"False") => {
                self.i += 5;
                Ok(PyVal::Bool(false))
            }
            _ => Err(self.err("unsupported value (a structured dtype?)")),
        }
    }
    fn int(&mut self) -> Result<u64, String> {
        self.ws();
        let start = self.i;
        let mut v: u64 = 0;
        while let Some(&c) = self.s.get(self.i).filter(|c| c.is_ascii_digit()) {
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add((c - b'0') as u64))
                .ok_or_else(|| self.err("a dimension overflows 64 bits"))?;
            self.i += 1;
        }
        if self.i == start {
            return Err(self.err("expected a dimension"));
        }
        // Python 2's long suffix, written by old NumPy versions.
        if self.s.get(self.i) == Some(&b'L') {
            self.i += 1;
        }
        Ok(v)
    }
}

pub(super) fn shape_text(shape: &[u64]) -> String {
    format!(
        "[{}]",
        shape
            .iter()
            .map(|d| d.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// Read array member `name` of `npz` (None when absent) as `T`s, checking its `.npy` header
/// before anything the size of the array is allocated: the dtype, the rank (`rank`), the
/// declared shape's size (checked products, at most [`MAX_ARRAY_BYTES`]), then `check` (given
/// the header and its shape as text: the caller's expected shape), and that the header and the
/// data it declares are exactly the member's declared size. The member is then read into
/// exactly that size, its CRC-32 checked.
pub(super) fn read_array<T: Elem>(
    npz: &mut Npz,
    name: &str,
    rank: usize,
    check: &dyn Fn(&NpyHeader, &str) -> Result<(), String>,
) -> Result<Option<ArrayD<T>>, String> {
    let Some(k) = npz.find(name) else {
        return Ok(None);
    };
    npz.check_declared(k)?;
    let e = npz.members[k].uncompressed;
    // The header first, from at most MAX_NPY_HEADER_BYTES of output.
    let h = parse_npy_header(&npz.head(k)?)?;
    let shape = shape_text(&h.shape);
    let big_endian =
        T::accepts(&h.descr).ok_or_else(|| format!("dtype `{}`, expected {}", h.descr, T::NAME))?;
    if h.shape.len() != rank {
        return Err(format!(
            "wrong rank: shape {shape} has {} axes, expected {rank}",
            h.shape.len(),
        ));
    }
    let bytes = h
        .shape
        .iter()
        .try_fold(T::SIZE as u64, |acc, &d| acc.checked_mul(d))
        .filter(|&b| b <= MAX_ARRAY_BYTES)
        .ok_or_else(|| {
            format!(
                "the declared shape {shape} is larger than the maximum of \
                 {MAX_ARRAY_BYTES} bytes per array (`MAX_ARRAY_BYTES`)"
            )
        })?;
    check(&h, &shape)?;
    let total = (h.data_offset as u64).checked_add(bytes);
    if total != Some(e) {
        return Err(format!(
            "the .npy header declares shape {shape} ({bytes} bytes after a {}-byte \
             header), but its zip entry holds {e} bytes (truncated or padded)",
            h.data_offset
        ));
    }
    // Now the whole member, into exactly the declared size.
    let out = npz.read_whole(k)?;
    let data = T::from_bytes(&out[h.data_offset..], big_endian);
    drop(out);
    let sh: Vec<usize> = h.shape.iter().map(|&d| d as usize).collect();
    let a = if h.fortran_order {
        Array::from_shape_vec(IxDyn(&sh).f(), data).map(|a| a.as_standard_layout().into_owned())
    } else {
        Array::from_shape_vec(IxDyn(&sh), data)
    };
    a.map(Some).map_err(|e| format!("shape {shape}: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_headers_parse_and_limits_hold() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let dict = b"{'descr': '<f4', 'fortran_order': False, 'shape': (3L, 64, 27), }   \n";
        b.extend((dict.len() as u16).to_le_bytes());
        b.extend(dict);
        let h = parse_npy_header(&b).unwrap();
        assert_eq!(h.shape, vec![3, 64, 27]);
        assert_eq!((h.descr.as_str(), h.fortran_order), ("<f4", false));
        assert_eq!(h.data_offset, b.len());
        for bad in [
            "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999999999999,), }\n",
            "{'descr': [('a', '<f4')], 'fortran_order': False, 'shape': (3,), }\n",
            "{'descr': '<f4', 'fortran_order': False, 'shape': (3,), 'x': 1}\n",
            "{'descr': '<f4', 'fortran_order': False}\n",
        ] {
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend((bad.len() as u16).to_le_bytes());
            b.extend(bad.as_bytes());
            assert!(parse_npy_header(&b).is_err(), "{bad}");
        }
        let mut big = b"\x93NUMPY\x02\x00".to_vec();
        big.extend(u32::MAX.to_le_bytes());
        let e = parse_npy_header(&big).unwrap_err();
        assert!(e.contains("MAX_NPY_HEADER_BYTES"), "{e}");
    }
}
