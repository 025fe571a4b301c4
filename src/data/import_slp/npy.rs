//! A bounded reader of single `.npy` files (NumPy's array format, versions 1–3) for the numeric
//! dtypes the SLP files use: the header is parsed by the dataset format's own parser (which
//! bounds its length and refuses anything but a plain dictionary), the declared shape is
//! multiplied with checked arithmetic and compared with [`MAX_NPY_FILE_BYTES`] and with the
//! file's actual size *before* any data is allocated, and the values are returned as `f64` in C
//! (row-major) order whatever the file's order.

use crate::core::fs::open_regular;
use crate::data::npz::parse_npy_header;
use crate::data::MAX_NPY_HEADER_BYTES;
use std::io::Read;
use std::path::Path;

/// Largest `.npy` file read, in bytes. An SLP pressure frame is 192 × 84 bytes (16 kB),
/// `PMcali.npy` 3 × 45 doubles, `physiqueData.npy` about 102 × 10 doubles and a 3D joint file
/// 24 × 3 values: 16 MiB is a thousand times the largest of them.
pub const MAX_NPY_FILE_BYTES: u64 = 16 << 20;

/// A numeric array read from a `.npy` file.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    /// The values in C (row-major) order.
    pub data: Vec<f64>,
    /// The file's dtype descriptor, e.g. `|u1` or `<f8`.
    pub descr: String,
}

impl NpyArray {
    /// The value at a C-order multi-index (the caller has checked the shape).
    pub fn at(&self, idx: &[usize]) -> f64 {
        let mut flat = 0usize;
        for (i, &k) in idx.iter().enumerate() {
            flat = flat * self.shape[i] + k;
        }
        self.data[flat]
    }
}

/// Element size and decoder of a supported dtype descriptor.
fn dtype(descr: &str) -> Option<(usize, bool, fn(&[u8], bool) -> f64)> {
    let (order, code) = match descr.as_bytes().first() {
        Some(b'<' | b'|' | b'=') => (false, &descr[1..]),
        Some(b'>') => (true, &descr[1..]),
        _ => (false, descr),
    };
    macro_rules! num {
        ($t:ty) => {{
            fn dec(b: &[u8], be: bool) -> f64 {
                let mut a = [0u8; std::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                (if be {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }
            Some((
                std::mem::size_of::<$t>(),
                order,
                dec as fn(&[u8], bool) -> f64,
            ))
        }};
    }
    match code {
        "u1" => num!(u8),
        "i1" => num!(i8),
        "u2" => num!(u16),
        "i2" => num!(i16),
        "u4" => num!(u32),
        "i4" => num!(i32),
        "u8" => num!(u64),
        "i8" => num!(i64),
        "f4" => num!(f32),
        "f8" => num!(f64),
        "b1" => {
            fn dec(b: &[u8], _: bool) -> f64 {
                (b[0] != 0) as u8 as f64
            }
            Some((1, false, dec as fn(&[u8], bool) -> f64))
        }
        _ => None,
    }
}

/// Read the whole of `path` (at most `limit` bytes, checked before and while reading). The
/// file is opened by [`open_regular`], so that a FIFO, a device or a folder in its place is
/// refused at once instead of blocking the open or never ending the read; the reason names
/// which it is.
pub fn read_bounded(path: &Path, limit: u64, limit_name: &str) -> Result<Vec<u8>, String> {
    let f = open_regular(path).map_err(|e| format!("cannot open: {e}"))?;
    let meta = f.metadata().map_err(|e| format!("cannot stat: {e}"))?;
    if meta.len() > limit {
        return Err(format!(
            "the file is {} bytes, more than the limit {limit_name} = {limit}",
            meta.len()
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    f.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read: {e}"))?;
    if bytes.len() as u64 > limit {
        return Err(format!(
            "the file grew past the limit {limit_name} = {limit} while it was read"
        ));
    }
    Ok(bytes)
}

/// Parse a `.npy` file's bytes. Errors say what is wrong and where (the byte offset where
/// it applies); the caller adds the file's name.
pub fn parse(bytes: &[u8]) -> Result<NpyArray, String> {
    let head = &bytes[..bytes.len().min(MAX_NPY_HEADER_BYTES)];
    let h = parse_npy_header(head)?;
    let Some((size, be, dec)) = dtype(&h.descr) else {
        return Err(format!(
            "dtype `{}` is not supported (expected a numeric dtype: u1…u8, i1…i8, f4, f8, b1)",
            h.descr
        ));
    };
    let mut count: u64 = 1;
    for &d in &h.shape {
        count = count
            .checked_mul(d)
            .ok_or_else(|| format!("the declared shape {:?} overflows 64 bits", h.shape))?;
    }
    let nbytes = count.checked_mul(size as u64).ok_or_else(|| {
        format!(
            "the declared shape {:?} overflows 64 bits of bytes",
            h.shape
        )
    })?;
    if nbytes > MAX_NPY_FILE_BYTES {
        return Err(format!(
            "the declared shape {:?} of {} needs {nbytes} bytes, more than the limit \
             MAX_NPY_FILE_BYTES = {MAX_NPY_FILE_BYTES}",
            h.shape, h.descr
        ));
    }
    let have = (bytes.len() - h.data_offset) as u64;
    if have != nbytes {
        return Err(format!(
            "the header (shape {:?}, dtype {}) declares {nbytes} bytes of data from offset {}, \
             the file has {have} ({})",
            h.shape,
            h.descr,
            h.data_offset,
            if have < nbytes {
                "truncated"
            } else {
                "trailing bytes"
            }
        ));
    }
    let shape: Vec<usize> = h.shape.iter().map(|&d| d as usize).collect();
    let raw: Vec<f64> = bytes[h.data_offset..]
        .chunks_exact(size)
        .map(|c| dec(c, be))
        .collect();
    let data = if h.fortran_order && shape.len() > 1 {
        // Column-major to row-major.
        let n = raw.len();
        let mut out = vec![0.0; n];
        let mut idx = vec![0usize; shape.len()];
        for v in raw {
            let mut flat = 0usize;
            for (i, &k) in idx.iter().enumerate() {
                flat = flat * shape[i] + k;
            }
            out[flat] = v;
            for (i, k) in idx.iter_mut().enumerate() {
                *k += 1;
                if *k < shape[i] {
                    break;
                }
                *k = 0;
            }
        }
        out
    } else {
        raw
    };
    Ok(NpyArray {
        shape,
        data,
        descr: h.descr,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A version-1 `.npy` file of `descr`, `shape`, `fortran` and raw data bytes.
    fn npy(descr: &str, shape: &[usize], fortran: bool, data: &[u8]) -> Vec<u8> {
        let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
        let shape = match dims.len() {
            1 => format!("({},)", dims[0]),
            _ => format!("({})", dims.join(", ")),
        };
        let mut dict = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
            if fortran { "True" } else { "False" }
        );
        while (10 + dict.len() + 1) % 64 != 0 {
            dict.push(' ');
        }
        dict.push('\n');
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        b.extend((dict.len() as u16).to_le_bytes());
        b.extend(dict.as_bytes());
        b.extend(data);
        b
    }

    #[test]
    fn reads_dtypes_and_orders() {
        let a = parse(&npy("|u1", &[2, 3], false, &[1, 2, 3, 4, 5, 6])).unwrap();
        assert_eq!(a.shape, vec![2, 3]);
        assert_eq!(a.at(&[1, 0]), 4.0);
        // The same matrix in Fortran order.
        let f = parse(&npy("|u1", &[2, 3], true, &[1, 4, 2, 5, 3, 6])).unwrap();
        assert_eq!(f.data, a.data);
        let d: Vec<u8> = [1.5f64, -2.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            parse(&npy("<f8", &[2], false, &d)).unwrap().data,
            vec![1.5, -2.0]
        );
        let be: Vec<u8> = [7i16, -3].iter().flat_map(|v| v.to_be_bytes()).collect();
        assert_eq!(
            parse(&npy(">i2", &[2], false, &be)).unwrap().data,
            vec![7.0, -3.0]
        );
    }

    #[test]
    fn refuses_what_it_cannot_read() {
        let e = parse(&npy("|u1", &[2, 3], false, &[1, 2, 3])).unwrap_err();
        assert!(
            e.contains("truncated") && e.contains("declares 6 bytes"),
            "{e}"
        );
        let e = parse(&npy("|u1", &[2], false, &[1, 2, 3])).unwrap_err();
        assert!(e.contains("trailing"), "{e}");
        let e = parse(&npy("<c16", &[1], false, &[0; 16])).unwrap_err();
        assert!(e.contains("not supported"), "{e}");
        let e = parse(&npy("<f8", &[1 << 20, 1 << 20], false, &[])).unwrap_err();
        assert!(e.contains("MAX_NPY_FILE_BYTES"), "{e}");
        let e = parse(&npy("<f8", &[1 << 62, 1 << 62], false, &[])).unwrap_err();
        assert!(e.contains("overflows"), "{e}");
        assert!(parse(b"not numpy").unwrap_err().contains("magic"));
    }
}
