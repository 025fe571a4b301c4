//! The bounded reader of named float32 arrays: trained weights (`weights.npz`) and checkpoints.
//!
//! The same reader as a participant file's: the file is opened only when it is a regular file
//! (a FIFO or a link to `/dev/zero` is refused at once), the zip structure is parsed within the
//! file's bounds, and each array's `.npy` header must declare float32 little-endian and exactly
//! the shape the caller expects before anything the size of the array is allocated; a member
//! inflates into exactly its declared size, its CRC-32 checked. A value that is not finite is
//! refused, with the array and the element's index. Members that are not asked for are ignored.

use super::npy::{self, NpyHeader};
use super::{open_regular, zip};
use crate::data::DataError;
use std::path::Path;

/// Read the float32 arrays `expected` (name, shape) of the `.npz` at `path`, in that order, each
/// as its elements in C order. Every error names the file and, where it applies, the array.
pub fn read_f32_arrays(
    path: &Path,
    expected: &[(String, Vec<usize>)],
) -> Result<Vec<Vec<f32>>, DataError> {
    let bad = |array: &str, msg: String| DataError::Array {
        path: path.to_path_buf(),
        array: array.into(),
        msg,
    };
    let (file, _) = open_regular(path)?;
    let mut npz = zip::Npz::open(file)
        .map_err(|msg| bad("(zip)", format!("not a readable npz file: {msg}")))?;
    let mut out = Vec::with_capacity(expected.len());
    for (name, shape) in expected {
        let check = |h: &NpyHeader, text: &str| {
            if h.descr != "<f4" {
                return Err(format!(
                    "dtype `{}`, expected float32 little-endian (`<f4`)",
                    h.descr
                ));
            }
            if !h
                .shape
                .iter()
                .map(|&d| d as usize)
                .eq(shape.iter().copied())
            {
                return Err(format!("shape {text}, expected {shape:?}"));
            }
            Ok(())
        };
        let a = npy::read_array::<f32>(&mut npz, name, shape.len(), &check)
            .map_err(|msg| bad(name, msg))?
            .ok_or_else(|| bad(name, "missing".into()))?;
        let (v, _) = a.into_raw_vec_and_offset();
        if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(bad(
                name,
                format!("element {i} (flat index) is {x}, not finite"),
            ));
        }
        out.push(v);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn expected(shapes: &[(&str, &[usize])]) -> Vec<(String, Vec<usize>)> {
        shapes
            .iter()
            .map(|(n, s)| (n.to_string(), s.to_vec()))
            .collect()
    }

    /// A zip file of stored `.npy` members (no zip64, no data descriptors).
    fn npz_of(members: &[(&str, Vec<u8>)]) -> Vec<u8> {
        let (mut out, mut cd) = (Vec::new(), Vec::new());
        for (name, data) in members {
            let name = format!("{name}.npy");
            let offset = out.len() as u32;
            let common = |v: &mut Vec<u8>| {
                v.extend(20u16.to_le_bytes()); // version needed
                v.extend([0u8; 4]); // flags, method (stored)
                v.extend([0u8, 0, 0x21, 0]); // time, date: 1980-01-01
                v.extend(crc32fast::hash(data).to_le_bytes());
                v.extend((data.len() as u32).to_le_bytes());
                v.extend((data.len() as u32).to_le_bytes());
                v.extend((name.len() as u16).to_le_bytes());
                v.extend(0u16.to_le_bytes()); // extra length
            };
            out.extend(0x0403_4b50u32.to_le_bytes());
            common(&mut out);
            out.extend(name.as_bytes());
            out.extend(data);
            cd.extend(0x0201_4b50u32.to_le_bytes());
            cd.extend(20u16.to_le_bytes()); // version made by
            common(&mut cd);
            cd.extend([0u8; 10]); // comment length, disk, attributes
            cd.extend(offset.to_le_bytes());
            cd.extend(name.as_bytes());
        }
        let cd_offset = out.len() as u32;
        out.extend(&cd);
        out.extend(0x0605_4b50u32.to_le_bytes());
        out.extend([0u8; 4]);
        out.extend((members.len() as u16).to_le_bytes());
        out.extend((members.len() as u16).to_le_bytes());
        out.extend((cd.len() as u32).to_le_bytes());
        out.extend(cd_offset.to_le_bytes());
        out.extend(0u16.to_le_bytes());
        out
    }

    /// A `.npy` header (version 1.0) declaring `shape` (Python tuple text), then `data`.
    fn npy_bytes(descr: &str, shape: &str, data: &[u8]) -> Vec<u8> {
        let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
        let mut h = b"\x93NUMPY\x01\x00".to_vec();
        h.extend(((dict.len() + pad + 1) as u16).to_le_bytes());
        h.extend(dict.as_bytes());
        h.extend(std::iter::repeat_n(b' ', pad));
        h.push(b'\n');
        h.extend(data);
        h
    }

    fn f32_bytes(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    fn err(path: &Path, shapes: &[(&str, &[usize])]) -> String {
        read_f32_arrays(path, &expected(shapes))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn reads_what_save_arrays_npz_writes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.npz");
        let a: Vec<f32> = (0..24).map(|i| i as f32 * 0.5).collect();
        let b = vec![-1.0f32, 2.0];
        crate::models::convnet::net::save_arrays_npz(
            &path,
            &[("a".into(), vec![2, 3, 4], &a), ("b".into(), vec![2], &b)],
        )
        .unwrap();
        let got = read_f32_arrays(&path, &expected(&[("b", &[2]), ("a", &[2, 3, 4])])).unwrap();
        assert_eq!(got, vec![b, a]);
        let e = err(&path, &[("c", &[2])]);
        assert!(
            e.contains("w.npz") && e.contains("`c`") && e.contains("missing"),
            "{e}"
        );
    }

    #[test]
    fn a_huge_declared_array_is_refused_at_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("weights.npz");
        // 2^34 elements (64 GiB) declared, 16 bytes present.
        let huge = npy_bytes("<f4", "(17179869184,)", &[0u8; 16]);
        std::fs::write(&path, npz_of(&[("conv1.bias", huge)])).unwrap();
        let t = Instant::now();
        let e = err(&path, &[("conv1.bias", &[64])]);
        assert!(t.elapsed() < Duration::from_secs(2), "{:?}", t.elapsed());
        assert!(
            e.contains("weights.npz")
                && e.contains("`conv1.bias`")
                && e.contains("[17179869184]")
                && e.contains("MAX_ARRAY_BYTES"),
            "{e}"
        );
        // Within MAX_ARRAY_BYTES (1 GiB) but not the expected shape: refused before reading.
        let big = npy_bytes("<f4", "(268435456,)", &[0u8; 16]);
        std::fs::write(&path, npz_of(&[("conv1.bias", big)])).unwrap();
        let e = err(&path, &[("conv1.bias", &[64])]);
        assert!(
            e.contains("`conv1.bias`") && e.contains("shape [268435456], expected [64]"),
            "{e}"
        );
    }

    #[test]
    fn wrong_shapes_dtypes_values_and_sizes_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("weights.npz");
        let ok = f32_bytes(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let cases: Vec<(Vec<u8>, &str)> = vec![
            (
                npy_bytes("<f4", "(3, 2)", &ok),
                "shape [3, 2], expected [2, 3]",
            ),
            (npy_bytes("<f4", "(6,)", &ok), "wrong rank"),
            (npy_bytes("<f8", "(2, 3)", &[0u8; 48]), "dtype `<f8`"),
            (
                npy_bytes(">f4", "(2, 3)", &ok),
                "expected float32 little-endian",
            ),
            (npy_bytes("<f4", "(2, 3)", &ok[..20]), "truncated or padded"),
            (
                npy_bytes(
                    "<f4",
                    "(2, 3)",
                    &f32_bytes(&[1.0, 2.0, 3.0, 4.0, f32::NAN, 6.0]),
                ),
                "element 4 (flat index) is NaN, not finite",
            ),
            (
                npy_bytes(
                    "<f4",
                    "(2, 3)",
                    &f32_bytes(&[f32::INFINITY, 0., 0., 0., 0., 0.]),
                ),
                "element 0 (flat index) is inf",
            ),
        ];
        for (bytes, what) in cases {
            std::fs::write(&path, npz_of(&[("fc.weight", bytes)])).unwrap();
            let e = err(&path, &[("fc.weight", &[2, 3])]);
            assert!(
                e.contains("weights.npz") && e.contains("`fc.weight`") && e.contains(what),
                "{what}: {e}"
            );
        }
        // A truncated file.
        std::fs::write(
            &path,
            npz_of(&[("fc.weight", npy_bytes("<f4", "(2, 3)", &ok))]),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 30]).unwrap();
        let e = err(&path, &[("fc.weight", &[2, 3])]);
        assert!(e.contains("weights.npz") && e.contains("truncated"), "{e}");
        // A member whose bytes were cut (its CRC no longer matches).
        let mut z = npz_of(&[("fc.weight", npy_bytes("<f4", "(2, 3)", &ok))]);
        let k = z.windows(4).position(|w| w == f32_bytes(&[3.0])).unwrap();
        z[k] ^= 1;
        std::fs::write(&path, z).unwrap();
        let e = err(&path, &[("fc.weight", &[2, 3])]);
        assert!(e.contains("`fc.weight`") && e.contains("CRC-32"), "{e}");
    }

    #[test]
    fn a_fifo_or_a_device_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("weights.npz");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o644) }, 0);
        let link = dir.path().join("zero.npz");
        std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
        for path in [fifo, link] {
            let t = Instant::now();
            let e = err(&path, &[("fc.weight", &[2, 3])]);
            assert!(t.elapsed() < Duration::from_secs(2));
            assert!(
                e.contains(&path.display().to_string()) && e.contains("not a regular file"),
                "{e}"
            );
        }
    }
}
