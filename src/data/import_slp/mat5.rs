//! A bounded reader of the subset of MATLAB's Level 5 MAT-file format (MATLAB 5 through 7.3's
//! v7 default, and what `scipy.io.savemat` writes) that SLP's joint files use: top-level
//! variables, each a plain data element or a zlib-compressed one (`miCOMPRESSED`), of which one
//! named numeric matrix (`mxDOUBLE_CLASS` … `mxUINT64_CLASS`, real, any number of dimensions,
//! its values stored in any numeric element type) is decoded to `f64` in MATLAB's column-major
//! order. Cells, structs, sparse, character, complex and v7.3 (HDF5) files are refused with the
//! variable and the byte offset.
//!
//! Why not a crate: `matfile`, the MAT-file reader on crates.io, is not among this project's
//! dependencies, and it would have to be audited and wrapped for hostile files (declared element
//! sizes, unbounded inflation of compressed variables) before use; the subset SLP needs is
//! small, so this reader is written to the same rules as the dataset format's own readers:
//! every declared size is checked against the bytes actually present (or, for a compressed
//! variable, against [`MAX_MAT_INFLATED_BYTES`] before inflating into a buffer of exactly that
//! size with the bounded inflater of the dataset format), every product of dimensions is checked
//! arithmetic, and nothing recurses, so time and memory are linear in the file.

use crate::data::npz::inflate_prefix;

/// Largest `.mat` file read, in bytes. SLP's `joints_gt_RGB.mat` is 3 × 14 × 45 doubles
/// (15 kB, less compressed): 16 MiB is a thousand times that.
pub const MAX_MAT_FILE_BYTES: u64 = 16 << 20;
/// Largest size a compressed variable may inflate to, in bytes (checked from its declared inner
/// size before anything is inflated).
pub const MAX_MAT_INFLATED_BYTES: usize = 64 << 20;
/// Most dimensions of a matrix.
pub const MAX_MAT_DIMS: usize = 16;

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;

/// A numeric matrix read from a MAT-file.
#[derive(Clone, Debug, PartialEq)]
pub struct MatMatrix {
    pub dims: Vec<usize>,
    /// Values in MATLAB's column-major order (the first index varies fastest).
    pub data: Vec<f64>,
}

impl MatMatrix {
    /// The value at a (0-based) multi-index; the caller has checked `dims`.
    pub fn at(&self, idx: &[usize]) -> f64 {
        let mut flat = 0usize;
        for i in (0..idx.len()).rev() {
            flat = flat * self.dims[i] + idx[i];
        }
        self.data[flat]
    }
}

#[derive(Clone, Copy)]
struct Reader<'a> {
    b: &'a [u8],
    be: bool,
    /// Offset of `b[0]` in the file, for messages (inside a compressed variable: the offset of
    /// that variable, and the message says "inflated").
    base: usize,
    inflated: bool,
}

/// One data element: type, payload range within the reader's bytes, and where the next starts.
struct Element {
    ty: u32,
    start: usize,
    len: usize,
    next: usize,
}

impl<'a> Reader<'a> {
    fn u32_at(&self, i: usize) -> u32 {
        let a = [self.b[i], self.b[i + 1], self.b[i + 2], self.b[i + 3]];
        if self.be {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    }
    fn at(&self, off: usize) -> String {
        if self.inflated {
            format!(
                "offset {} (of the compressed variable at offset {})",
                off, self.base
            )
        } else {
            format!("offset {}", self.base + off)
        }
    }
    /// The data element whose tag starts at `off` (within `end`).
    fn element(&self, off: usize, end: usize) -> Result<Element, String> {
        if end.saturating_sub(off) < 8 {
            return Err(format!(
                "{}: a data element tag needs 8 bytes, {} remain (truncated)",
                self.at(off),
                end.saturating_sub(off)
            ));
        }
        let first = self.u32_at(off);
        if first >> 16 != 0 {
            // Small data element: type and size in one word, up to 4 bytes of data.
            let len = (first >> 16) as usize;
            if len > 4 {
                return Err(format!(
                    "{}: a small data element declares {len} bytes (at most 4)",
                    self.at(off)
                ));
            }
            return Ok(Element {
                ty: first & 0xFFFF,
                start: off + 4,
                len,
                next: off + 8,
            });
        }
        let ty = first;
        let len = self.u32_at(off + 4) as usize;
        let start = off + 8;
        if len > end - start {
            return Err(format!(
                "{}: the data element declares {len} bytes, {} remain (truncated or corrupt)",
                self.at(off),
                end - start
            ));
        }
        let mut next = start + len;
        if ty != MI_COMPRESSED {
            next = (next + 7) & !7;
        }
        Ok(Element {
            ty,
            start,
            len,
            next: next.min(end),
        })
    }
}

fn elem_size(ty: u32) -> Option<usize> {
    match ty {
        MI_INT8 | MI_UINT8 => Some(1),
        MI_INT16 | MI_UINT16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

fn decode(ty: u32, b: &[u8], be: bool) -> f64 {
    macro_rules! d {
        ($t:ty) => {{
            let mut a = [0u8; std::mem::size_of::<$t>()];
            a.copy_from_slice(b);
            (if be {
                <$t>::from_be_bytes(a)
            } else {
                <$t>::from_le_bytes(a)
            }) as f64
        }};
    }
    match ty {
        MI_INT8 => d!(i8),
        MI_UINT8 => d!(u8),
        MI_INT16 => d!(i16),
        MI_UINT16 => d!(u16),
        MI_INT32 => d!(i32),
        MI_UINT32 => d!(u32),
        MI_SINGLE => d!(f32),
        MI_DOUBLE => d!(f64),
        MI_INT64 => d!(i64),
        _ => d!(u64),
    }
}

/// What a `miMATRIX` element holds, decoded when its name is the one asked for.
enum Var {
    Other(String),
    Found(MatMatrix),
}

fn class_name(c: u32) -> &'static str {
    match c {
        1 => "cell",
        2 => "struct",
        3 => "object",
        4 => "char",
        5 => "sparse",
        6..=15 => "numeric",
        _ => "unknown",
    }
}

/// Parse the `miMATRIX` payload `[start, end)` of `r`.
fn matrix(r: &Reader, start: usize, end: usize, want: &str) -> Result<Var, String> {
    let flags = r.element(start, end)?;
    if flags.ty != MI_UINT32 || flags.len != 8 {
        return Err(format!(
            "{}: the array flags are not 8 bytes of miUINT32",
            r.at(start)
        ));
    }
    let word = r.u32_at(flags.start);
    let class = word & 0xFF;
    let complex = word & 0x0800 != 0;
    let dims_el = r.element(flags.next, end)?;
    if dims_el.ty != MI_INT32 || dims_el.len % 4 != 0 || dims_el.len / 4 > MAX_MAT_DIMS {
        return Err(format!(
            "{}: the dimensions are not 1–{MAX_MAT_DIMS} miINT32 values",
            r.at(flags.next)
        ));
    }
    let dims: Vec<usize> = (0..dims_el.len / 4)
        .map(|i| r.u32_at(dims_el.start + 4 * i) as i32)
        .map(|d| d.max(-1) as isize)
        .map(|d| if d < 0 { usize::MAX } else { d as usize })
        .collect();
    if dims.contains(&usize::MAX) {
        return Err(format!("{}: a negative dimension", r.at(flags.next)));
    }
    let name_el = r.element(dims_el.next, end)?;
    if name_el.ty != MI_INT8 {
        return Err(format!(
            "{}: the array name is not miINT8",
            r.at(dims_el.next)
        ));
    }
    let name =
        String::from_utf8_lossy(&r.b[name_el.start..name_el.start + name_el.len]).into_owned();
    if name != want {
        return Ok(Var::Other(name));
    }
    if !(6..=15).contains(&class) {
        return Err(format!(
            "{}: variable `{name}` is a {} array (class {class}), not a numeric matrix",
            r.at(start),
            class_name(class)
        ));
    }
    if complex {
        return Err(format!(
            "{}: variable `{name}` is complex, not real",
            r.at(start)
        ));
    }
    let mut count: usize = 1;
    for &d in &dims {
        count = count.checked_mul(d).ok_or_else(|| {
            format!(
                "{}: variable `{name}`: dimensions {dims:?} overflow",
                r.at(start)
            )
        })?;
    }
    let re = r.element(name_el.next, end)?;
    let Some(size) = elem_size(re.ty) else {
        return Err(format!(
            "{}: variable `{name}`: data type {} is not a numeric type",
            r.at(name_el.next),
            re.ty
        ));
    };
    if count.checked_mul(size) != Some(re.len) {
        return Err(format!(
            "{}: variable `{name}`: dimensions {dims:?} need {count} values, the data holds {} bytes of {size}-byte values",
            r.at(name_el.next),
            re.len
        ));
    }
    let data = r.b[re.start..re.start + re.len]
        .chunks_exact(size)
        .map(|c| decode(re.ty, c, r.be))
        .collect();
    Ok(Var::Found(MatMatrix { dims, data }))
}

/// Inflate a zlib stream (RFC 1950) whose content is one data element: its tag is inflated
/// first, its declared size checked against [`MAX_MAT_INFLATED_BYTES`], then exactly that
/// many bytes are inflated.
fn inflate_element(z: &[u8], be: bool, at: &str) -> Result<Vec<u8>, String> {
    if z.len() < 2 {
        return Err(format!("{at}: the compressed variable is truncated"));
    }
    let (cmf, flg) = (z[0], z[1]);
    if cmf & 0x0F != 8 || (u16::from(cmf) << 8 | u16::from(flg)) % 31 != 0 || flg & 0x20 != 0 {
        return Err(format!(
            "{at}: the compressed variable is not a zlib stream"
        ));
    }
    let raw = &z[2..];
    let mut tag = [0u8; 8];
    let n = inflate_prefix(raw, &mut tag).map_err(|e| format!("{at}: {e}"))?;
    if n < 8 {
        return Err(format!(
            "{at}: the compressed variable inflates to {n} bytes, less than a tag"
        ));
    }
    let w = |i: usize| {
        let a = [tag[i], tag[i + 1], tag[i + 2], tag[i + 3]];
        if be {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    };
    let len = if w(0) >> 16 != 0 { 0 } else { w(4) as usize };
    let total = len
        .checked_add(8)
        .filter(|&t| t <= MAX_MAT_INFLATED_BYTES)
        .ok_or_else(|| {
            format!(
                "{at}: the compressed variable declares {len} bytes, more than the limit \
                 MAX_MAT_INFLATED_BYTES = {MAX_MAT_INFLATED_BYTES}"
            )
        })?;
    let mut out = vec![0u8; total];
    let got = inflate_prefix(raw, &mut out).map_err(|e| format!("{at}: {e}"))?;
    if got < total {
        return Err(format!(
            "{at}: the compressed variable inflates to {got} of the {total} bytes its tag declares (truncated)"
        ));
    }
    Ok(out)
}

/// The numeric matrix `name` of a Level 5 MAT-file's bytes. Errors name the byte offset and the
/// reason; the caller adds the file's name.
pub fn read_matrix(bytes: &[u8], name: &str) -> Result<MatMatrix, String> {
    if bytes.len() >= 8 && &bytes[..8] == b"\x89HDF\r\n\x1a\n"
        || bytes.len() >= 512 && bytes[512..].starts_with(b"\x89HDF")
    {
        return Err("a MATLAB v7.3 (HDF5) file; save it with `-v7` or scipy.io.savemat".into());
    }
    if bytes.len() < 128 {
        return Err(format!(
            "offset 0: {} bytes, shorter than the 128-byte MAT-file header",
            bytes.len()
        ));
    }
    let be = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        _ => {
            return Err(
                "offset 126: no endian indicator (`IM`/`MI`): not a Level 5 MAT-file".into(),
            )
        }
    };
    let r = Reader {
        b: bytes,
        be,
        base: 0,
        inflated: false,
    };
    let mut off = 128;
    let mut seen = Vec::new();
    while off < bytes.len() {
        let el = r.element(off, bytes.len())?;
        let var = match el.ty {
            MI_MATRIX => matrix(&r, el.start, el.start + el.len, name)?,
            MI_COMPRESSED => {
                let inner = inflate_element(&bytes[el.start..el.start + el.len], be, &r.at(off))?;
                let ri = Reader {
                    b: &inner,
                    be,
                    base: off,
                    inflated: true,
                };
                let ie = ri.element(0, inner.len())?;
                if ie.ty != MI_MATRIX {
                    return Err(format!(
                        "{}: the compressed variable holds data type {}, not a matrix",
                        r.at(off),
                        ie.ty
                    ));
                }
                matrix(&ri, ie.start, ie.start + ie.len, name)?
            }
            t => {
                return Err(format!(
                    "{}: top-level data type {t} is not a matrix (14) or compressed (15)",
                    r.at(off)
                ))
            }
        };
        match var {
            Var::Found(m) => return Ok(m),
            Var::Other(n) => seen.push(n),
        }
        if el.next <= off {
            break;
        }
        off = el.next;
    }
    Err(format!(
        "no variable `{name}` (the file holds {})",
        if seen.is_empty() {
            "none".to_string()
        } else {
            seen.iter()
                .map(|s| format!("`{s}`"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    ))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    fn tag(ty: u32, len: usize) -> Vec<u8> {
        let mut v = ty.to_le_bytes().to_vec();
        v.extend((len as u32).to_le_bytes());
        v
    }
    fn pad8(v: &mut Vec<u8>) {
        while !v.len().is_multiple_of(8) {
            v.push(0);
        }
    }

    /// A little-endian MAT-file with one uncompressed double matrix, as scipy writes it.
    pub(crate) fn mat_file(name: &str, dims: &[usize], col_major: &[f64]) -> Vec<u8> {
        let mut body = Vec::new();
        body.extend(tag(MI_UINT32, 8));
        body.extend(6u32.to_le_bytes());
        body.extend(0u32.to_le_bytes());
        body.extend(tag(MI_INT32, 4 * dims.len()));
        for d in dims {
            body.extend((*d as i32).to_le_bytes());
        }
        pad8(&mut body);
        body.extend(tag(MI_INT8, name.len()));
        body.extend(name.as_bytes());
        pad8(&mut body);
        body.extend(tag(MI_DOUBLE, 8 * col_major.len()));
        for v in col_major {
            body.extend(v.to_le_bytes());
        }
        pad8(&mut body);
        let mut f = vec![b' '; 116];
        f[..10].copy_from_slice(b"MATLAB 5.0");
        f.extend([0u8; 8]);
        f.extend(0x0100u16.to_le_bytes());
        f.extend(b"IM");
        f.extend(tag(MI_MATRIX, body.len()));
        f.extend(body);
        f
    }

    #[test]
    fn reads_a_matrix_in_column_major_order() {
        let data: Vec<f64> = (0..24).map(|v| v as f64).collect();
        let b = mat_file("joints_gt", &[2, 3, 4], &data);
        let m = read_matrix(&b, "joints_gt").unwrap();
        assert_eq!(m.dims, vec![2, 3, 4]);
        assert_eq!(m.at(&[1, 0, 0]), 1.0);
        assert_eq!(m.at(&[0, 1, 0]), 2.0);
        assert_eq!(m.at(&[1, 2, 3]), 23.0);
        let e = read_matrix(&b, "other").unwrap_err();
        assert!(
            e.contains("no variable `other`") && e.contains("`joints_gt`"),
            "{e}"
        );
    }

    #[test]
    fn refuses_lies_about_sizes() {
        let data = vec![0.0; 6];
        let mut b = mat_file("x", &[2, 3], &data);
        // Dimensions that need more values than the data holds.
        let dims_at = 128 + 8 + 16 + 8;
        b[dims_at..dims_at + 4].copy_from_slice(&1000i32.to_le_bytes());
        let e = read_matrix(&b, "x").unwrap_err();
        assert!(e.contains("need 3000 values"), "{e}");
        // A top-level element that declares more bytes than the file has.
        let mut t = mat_file("x", &[2, 3], &data);
        t[132..136].copy_from_slice(&u32::MAX.to_le_bytes());
        let e = read_matrix(&t, "x").unwrap_err();
        assert!(e.contains("offset 128") && e.contains("truncated"), "{e}");
        assert!(read_matrix(&t[..100], "x").unwrap_err().contains("header"));
        let mut n = mat_file("x", &[2, 3], &data);
        n[126..128].copy_from_slice(b"XX");
        assert!(read_matrix(&n, "x").unwrap_err().contains("endian"));
    }

    #[test]
    fn compressed_bombs_are_refused_before_inflating() {
        // A zlib stream whose inner tag declares 2 GB: refused from the tag alone.
        let inner = tag(MI_MATRIX, 2_000_000_000);
        // Stored (uncompressed) deflate block holding the 8-byte tag.
        let mut z = vec![0x78, 0x01, 0x01, 8, 0, !8u8, 0xFF];
        z.extend(&inner);
        let mut f = mat_file("x", &[1], &[0.0])[..128].to_vec();
        f.extend(tag(MI_COMPRESSED, z.len()));
        f.extend(&z);
        let e = read_matrix(&f, "x").unwrap_err();
        assert!(
            e.contains("MAX_MAT_INFLATED_BYTES") && e.contains("offset 128"),
            "{e}"
        );
    }
}
