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
//! every declared size is checked against the bytes actually present, every product of
//! dimensions is checked arithmetic, and nothing recurses, so time and memory are linear in the
//! file.
//!
//! Compressed variables are inflated by `flate2`'s zlib decoder, in two steps: first a short
//! prefix ([`NAME_PREFIX_BYTES`]), enough for the variable's tag, flags, dimensions and name;
//! a variable with another name is skipped there, without inflating the rest. The variable
//! asked for is inflated to the end of its zlib stream, so that the stream's Adler-32 checksum
//! is checked, and no further than its tag declares. Every byte inflated from one file counts
//! against one budget, [`MAX_MAT_INFLATED_BYTES`], so that a file of many compressed decoys
//! costs at most that much work, and a file holds at most [`MAX_MAT_VARIABLES`] variables.

use flate2::read::ZlibDecoder;
use std::io::Read;

/// Largest `.mat` file read, in bytes. SLP's `joints_gt_RGB.mat` is 3 × 14 × 45 doubles
/// (15 kB, less compressed): 16 MiB is a thousand times that.
pub const MAX_MAT_FILE_BYTES: u64 = 16 << 20;
/// Most bytes inflated from one file's compressed variables, all of them together (the
/// variable read and the name prefixes of those skipped); a variable whose tag declares more
/// than what is left is refused before it is inflated.
pub const MAX_MAT_INFLATED_BYTES: usize = 64 << 20;
/// Most top-level variables in one file (SLP's joint files hold one).
pub const MAX_MAT_VARIABLES: usize = 1024;
/// Bytes inflated from a compressed variable to read its name: the 8-byte tag, 16 bytes of
/// flags, at most 8 + 4 × [`MAX_MAT_DIMS`] of dimensions and 8 + [`MAX_MAT_NAME_BYTES`] of name.
pub const NAME_PREFIX_BYTES: usize = 8 + 16 + 8 + 4 * MAX_MAT_DIMS + 8 + MAX_MAT_NAME_BYTES;
/// Longest variable name (MATLAB's own limit is 63 characters).
pub const MAX_MAT_NAME_BYTES: usize = 256;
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
    /// The size a data element's tag at `off` declares, when its 8 bytes lie within `end`.
    fn declared_len(&self, off: usize, end: usize) -> Option<usize> {
        if end.saturating_sub(off) < 8 {
            return None;
        }
        let first = self.u32_at(off);
        Some(if first >> 16 != 0 {
            (first >> 16) as usize
        } else {
            self.u32_at(off + 4) as usize
        })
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
        // A data element's payload is padded to a multiple of 8 bytes, counted from the
        // element (which need not lie at a multiple of 8 after a compressed one); a compressed
        // element is not padded.
        let next = if ty == MI_COMPRESSED {
            start + len
        } else {
            start + len.div_ceil(8) * 8
        };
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

/// The sub-elements of a `miMATRIX` payload up to its name.
struct Header {
    class: u32,
    complex: bool,
    dims: Vec<usize>,
    name: String,
    /// Where the real part's data element starts.
    data_at: usize,
}

/// Parse the flags, dimensions and name of the `miMATRIX` payload `[start, end)` of `r` (for a
/// compressed variable, `end` may be that of a prefix).
fn header(r: &Reader, start: usize, end: usize) -> Result<Header, String> {
    let flags = r.element(start, end)?;
    if flags.ty != MI_UINT32 || flags.len != 8 {
        return Err(format!(
            "{}: the array flags are not 8 bytes of miUINT32",
            r.at(start)
        ));
    }
    let word = r.u32_at(flags.start);
    let dims_el = r.element(flags.next, end)?;
    if dims_el.ty != MI_INT32 || dims_el.len % 4 != 0 || dims_el.len / 4 > MAX_MAT_DIMS {
        return Err(format!(
            "{}: the dimensions are not 1–{MAX_MAT_DIMS} miINT32 values",
            r.at(flags.next)
        ));
    }
    let dims: Vec<usize> = (0..dims_el.len / 4)
        .map(|i| r.u32_at(dims_el.start + 4 * i) as i32)
        .map(|d| usize::try_from(d).unwrap_or(usize::MAX))
        .collect();
    if dims.contains(&usize::MAX) {
        return Err(format!("{}: a negative dimension", r.at(flags.next)));
    }
    if let Some(len) = r.declared_len(dims_el.next, end) {
        if len > MAX_MAT_NAME_BYTES {
            return Err(format!(
                "{}: the array name declares {len} bytes, more than MAX_MAT_NAME_BYTES = {MAX_MAT_NAME_BYTES}",
                r.at(dims_el.next)
            ));
        }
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
    Ok(Header {
        class: word & 0xFF,
        complex: word & 0x0800 != 0,
        dims,
        name,
        data_at: name_el.next,
    })
}

/// Decode the numeric matrix whose header is `h`, from its data element (within `end`).
fn body(r: &Reader, h: Header, start: usize, end: usize) -> Result<MatMatrix, String> {
    let Header {
        class,
        complex,
        dims,
        name,
        data_at,
    } = h;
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
    let re = r.element(data_at, end)?;
    let Some(size) = elem_size(re.ty) else {
        return Err(format!(
            "{}: variable `{name}`: data type {} is not a numeric type",
            r.at(data_at),
            re.ty
        ));
    };
    if count.checked_mul(size) != Some(re.len) {
        return Err(format!(
            "{}: variable `{name}`: dimensions {dims:?} need {count} values, the data holds {} bytes of {size}-byte values",
            r.at(data_at),
            re.len
        ));
    }
    let data = r.b[re.start..re.start + re.len]
        .chunks_exact(size)
        .map(|c| decode(re.ty, c, r.be))
        .collect();
    Ok(MatMatrix { dims, data })
}

/// Adler-32 (RFC 1950) of `b`, to say when a zlib stream's checksum is what is wrong.
fn adler32(b: &[u8]) -> u32 {
    let (mut a, mut s) = (1u32, 0u32);
    for chunk in b.chunks(5552) {
        for &x in chunk {
            a += u32::from(x);
            s += a;
        }
        a %= 65_521;
        s %= 65_521;
    }
    (s << 16) | a
}

/// Why the zlib stream `z` failed with `e`: a checksum that does not match the inflated bytes
/// is named as such (found by inflating the raw deflate data again, at most `limit` bytes).
fn stream_error(z: &[u8], limit: usize, at: &str, e: std::io::Error) -> String {
    let checksum = (|| {
        let mut d = flate2::read::DeflateDecoder::new(z.get(2..)?);
        let mut out = Vec::new();
        (&mut d).take(limit as u64 + 1).read_to_end(&mut out).ok()?;
        let end = 2 + usize::try_from(d.total_in()).ok()?;
        let stored = u32::from_be_bytes(z.get(end..end + 4)?.try_into().ok()?);
        let got = adler32(&out);
        (out.len() <= limit && stored != got).then_some((stored, got))
    })();
    match checksum {
        Some((stored, got)) => format!(
            "{at}: the compressed variable's zlib stream is corrupt: its Adler-32 checksum is \
             {stored:#010x}, the inflated bytes' is {got:#010x}"
        ),
        None => {
            format!("{at}: the compressed variable's zlib stream is corrupt or truncated ({e})")
        }
    }
}

/// What the start of a compressed variable says: its inflated prefix and declared size.
struct Prefix {
    bytes: Vec<u8>,
    /// Bytes the whole inflated element takes (tag included), as its tag declares.
    total: usize,
}

/// Inflate the first [`NAME_PREFIX_BYTES`] of the compressed variable `z` (at most what is
/// left of `budget`, which it reduces) and check its tag: a `miMATRIX` of at most
/// [`MAX_MAT_INFLATED_BYTES`].
fn inflate_prefix(z: &[u8], be: bool, budget: &mut usize, at: &str) -> Result<Prefix, String> {
    let want = NAME_PREFIX_BYTES.min(*budget);
    let mut bytes = Vec::with_capacity(want);
    let read = ZlibDecoder::new(z)
        .take(want as u64)
        .read_to_end(&mut bytes);
    *budget -= bytes.len();
    if bytes.len() < 8 {
        return Err(match read {
            Err(e) => stream_error(z, NAME_PREFIX_BYTES, at, e),
            Ok(_) if want < 8 => budget_error(at),
            Ok(n) => {
                format!("{at}: the compressed variable inflates to {n} bytes, less than a tag")
            }
        });
    }
    let w = |i: usize| {
        let a = [bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]];
        if be {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    };
    if w(0) != MI_MATRIX {
        return Err(format!(
            "{at}: the compressed variable holds data type {}, not a matrix (14)",
            w(0)
        ));
    }
    let len = w(4) as usize;
    let total = len
        .checked_add(8)
        .filter(|&t| t <= MAX_MAT_INFLATED_BYTES)
        .ok_or_else(|| {
            format!(
                "{at}: the compressed variable declares {len} bytes, more than the limit \
                 MAX_MAT_INFLATED_BYTES = {MAX_MAT_INFLATED_BYTES}"
            )
        })?;
    if let Err(e) = read {
        return Err(stream_error(z, NAME_PREFIX_BYTES, at, e));
    }
    Ok(Prefix { bytes, total })
}

fn budget_error(at: &str) -> String {
    format!(
        "{at}: the file's compressed variables inflate to more than the limit \
         MAX_MAT_INFLATED_BYTES = {MAX_MAT_INFLATED_BYTES} bytes in all"
    )
}

/// Inflate the whole compressed variable `z`, which its tag says is `total` bytes, to the end
/// of its zlib stream (where the decoder checks the Adler-32 checksum); bytes after the element
/// are read and dropped. Everything inflated counts against `budget`.
fn inflate_all(z: &[u8], total: usize, budget: &mut usize, at: &str) -> Result<Vec<u8>, String> {
    if total > *budget {
        return Err(budget_error(at));
    }
    let mut d = ZlibDecoder::new(z);
    let mut out = Vec::with_capacity(total.min(1 << 20));
    let limit = *budget;
    if let Err(e) = (&mut d).take(total as u64).read_to_end(&mut out) {
        return Err(stream_error(z, limit, at, e));
    }
    *budget -= out.len();
    if out.len() < total {
        return Err(format!(
            "{at}: the compressed variable inflates to {} of the {total} bytes its tag declares (truncated)",
            out.len()
        ));
    }
    let rest = std::io::copy(&mut (&mut d).take(*budget as u64 + 1), &mut std::io::sink())
        .map_err(|e| stream_error(z, limit, at, e))?;
    if rest > *budget as u64 {
        return Err(budget_error(at));
    }
    *budget -= rest as usize;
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
    let mut seen: Vec<String> = Vec::new();
    let mut budget = MAX_MAT_INFLATED_BYTES;
    while off < bytes.len() {
        if seen.len() == MAX_MAT_VARIABLES {
            return Err(format!(
                "{}: more than MAX_MAT_VARIABLES = {MAX_MAT_VARIABLES} variables, none named `{name}`",
                r.at(off)
            ));
        }
        let el = r.element(off, bytes.len())?;
        let var = match el.ty {
            MI_MATRIX => {
                let end = el.start + el.len;
                let h = header(&r, el.start, end)?;
                if h.name == name {
                    return body(&r, h, el.start, end);
                }
                h.name
            }
            MI_COMPRESSED => {
                let z = &bytes[el.start..el.start + el.len];
                let at = r.at(off);
                let p = inflate_prefix(z, be, &mut budget, &at)?;
                let ri = Reader {
                    b: &p.bytes,
                    be,
                    base: off,
                    inflated: true,
                };
                let h = header(&ri, 8, p.total.min(p.bytes.len()))?;
                if h.name == name {
                    // The prefix is inflated again, as the start of the whole.
                    budget += p.bytes.len();
                    let inner = inflate_all(z, p.total, &mut budget, &at)?;
                    let ri = Reader { b: &inner, ..ri };
                    let h = header(&ri, 8, p.total)?;
                    return body(&ri, h, 8, p.total);
                }
                h.name
            }
            t => {
                return Err(format!(
                    "{}: top-level data type {t} is not a matrix (14) or compressed (15)",
                    r.at(off)
                ))
            }
        };
        seen.push(var);
        if el.next <= off {
            break;
        }
        off = el.next;
    }
    Err(format!(
        "no variable `{name}` (the file holds {})",
        listed(&seen)
    ))
}

/// The names of `seen`, the first few of them.
fn listed(seen: &[String]) -> String {
    const SHOWN: usize = 8;
    if seen.is_empty() {
        return "none".to_string();
    }
    let mut s = seen
        .iter()
        .take(SHOWN)
        .map(|n| format!("`{}`", n.chars().take(64).collect::<String>()))
        .collect::<Vec<_>>()
        .join(", ");
    if seen.len() > SHOWN {
        s.push_str(&format!(" and {} more", seen.len() - SHOWN));
    }
    s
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

    /// `el` (a whole data element) as a `miCOMPRESSED` element.
    fn compress(el: &[u8]) -> Vec<u8> {
        use std::io::Write;
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        e.write_all(el).unwrap();
        let z = e.finish().unwrap();
        let mut v = tag(MI_COMPRESSED, z.len());
        v.extend(z);
        v
    }

    /// The variables of `mat_file(name, …)` after its header, as one element.
    fn element(name: &str, dims: &[usize], data: &[f64]) -> Vec<u8> {
        mat_file(name, dims, data)[128..].to_vec()
    }

    fn with_header(body: &[u8]) -> Vec<u8> {
        let mut f = mat_file("x", &[1], &[0.0])[..128].to_vec();
        f.extend(body);
        f
    }

    #[test]
    fn reads_compressed_variables_after_skipping_others_by_their_name() {
        let data: Vec<f64> = (0..24).map(|v| v as f64 * 0.5).collect();
        let mut body = compress(&element("decoy", &[2, 2], &[9.0; 4]));
        body.extend(element("plain", &[1], &[1.0]));
        body.extend(compress(&element("joints_gt", &[2, 3, 4], &data)));
        let m = read_matrix(&with_header(&body), "joints_gt").unwrap();
        assert_eq!(m.dims, vec![2, 3, 4]);
        assert_eq!(m.data, data);
        let e = read_matrix(&with_header(&body), "other").unwrap_err();
        assert!(e.contains("`decoy`, `plain`, `joints_gt`"), "{e}");
    }

    #[test]
    fn a_wrong_checksum_is_named() {
        let mut body = compress(&element("joints_gt", &[3], &[1.0, 2.0, 3.0]));
        let n = body.len();
        body[n - 1] ^= 0x5A;
        let e = read_matrix(&with_header(&body), "joints_gt").unwrap_err();
        assert!(
            e.contains("offset 128") && e.contains("Adler-32 checksum"),
            "{e}"
        );
        // The same stream cut short.
        let mut cut = compress(&element("joints_gt", &[3], &[1.0, 2.0, 3.0]));
        cut.truncate(cut.len() - 6);
        let len = (cut.len() - 8) as u32;
        cut[4..8].copy_from_slice(&len.to_le_bytes());
        let e = read_matrix(&with_header(&cut), "joints_gt").unwrap_err();
        assert!(e.contains("corrupt or truncated"), "{e}");
    }

    #[test]
    fn decoys_cost_only_their_names_and_the_file_has_one_budget() {
        // A decoy of 32 MiB: skipped after its prefix, however large it inflates.
        let n = (32 << 20) / 8;
        let decoy = compress(&element("decoy", &[1, n], &vec![0.0; n]));
        let real = compress(&element("joints_gt", &[1], &[5.0]));
        let mut body = Vec::new();
        for _ in 0..8 {
            body.extend(&decoy);
        }
        body.extend(&real);
        let t = std::time::Instant::now();
        assert_eq!(
            read_matrix(&with_header(&body), "joints_gt").unwrap().data,
            [5.0]
        );
        assert!(
            t.elapsed() < std::time::Duration::from_secs(2),
            "{:?}",
            t.elapsed()
        );
        // The variable asked for may take most of the file's budget.
        let m = (40 << 20) / 8;
        let big = compress(&element("joints_gt", &[1, m], &vec![0.0; m]));
        assert_eq!(
            read_matrix(&with_header(&big), "joints_gt")
                .unwrap()
                .data
                .len(),
            m
        );
        // Too many variables.
        let mut many = Vec::new();
        for _ in 0..=MAX_MAT_VARIABLES {
            many.extend(element("x", &[1], &[0.0]));
        }
        let e = read_matrix(&with_header(&many), "joints_gt").unwrap_err();
        assert!(e.contains("MAX_MAT_VARIABLES"), "{e}");
        // A name longer than a name may be.
        let long = "n".repeat(MAX_MAT_NAME_BYTES + 1);
        let e =
            read_matrix(&with_header(&compress(&element(&long, &[1], &[0.0]))), "x").unwrap_err();
        assert!(e.contains("MAX_MAT_NAME_BYTES"), "{e}");
        // And a listing of many names stays short.
        let e = read_matrix(&with_header(&many[..72 * 20]), "joints_gt").unwrap_err();
        assert!(e.contains("and ") && e.len() < 400, "{e}");
    }

    #[test]
    fn adler32_is_rfc_1950s() {
        // RFC 1950's example value for "Wikipedia".
        assert_eq!(adler32(b"Wikipedia"), 0x11E6_0398);
        assert_eq!(adler32(b""), 1);
    }
}
