//! Hostile and broken datasets: each is the tiny simulated study (`bedpose simulate --preset
//! tiny`) with one thing made wrong, checked with the real binary (`bedpose inspect` and
//! `bedpose verify`) under a 1 GiB address-space limit and a 20 s kill timeout. Each must be
//! refused with exit 2 and a message naming the file and the reason: never a panic, an abort
//! or an allocation the size of what the file claims.
//!
//! Most tampered files are given a manifest that records their new sha256, as a hostile dataset
//! would, so that the structural checks (not the checksum) are what refuses them.

use crate::util::{run_limited, simulate_tiny, Limits};
use bedpose::data::{Manifest, ParticipantData};
use ndarray_npy::WriteNpyExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Address-space limit of every run (bytes).
const MEM_LIMIT: u64 = 1 << 30;
/// Every run is killed (and the test fails) after this long.
const TIMEOUT: Duration = Duration::from_secs(20);

/// Run `bedpose <args>` under [`MEM_LIMIT`] and [`TIMEOUT`]: (exit code, stdout, stderr).
fn bedpose_limited(args: &[&std::ffi::OsStr]) -> (Option<i32>, String, String) {
    let logs = tempfile::tempdir().expect("tempdir");
    let limits = Limits {
        memory_kib: MEM_LIMIT / 1024,
        timeout: TIMEOUT,
    };
    let (out, err) = (logs.path().join("stdout"), logs.path().join("stderr"));
    let r = run_limited(args, (&out, &err), limits, |_| {});
    assert!(!r.hung, "`bedpose {args:?}`: {r}");
    (r.code, r.stdout, r.stderr)
}

/// `bedpose inspect` and `bedpose verify` must both refuse `dir` with exit 2 and every fragment
/// on stderr.
fn refused(dir: &Path, fragments: &[&str]) {
    for verb in ["inspect", "verify"] {
        let (code, _, stderr) = bedpose_limited(&[verb.as_ref(), dir.as_os_str()]);
        assert_eq!(
            code,
            Some(2),
            "`bedpose {verb}` must exit 2 (not panic, abort or run out of memory): {stderr}"
        );
        assert!(!stderr.contains("panicked"), "{verb}: {stderr}");
        for f in fragments {
            assert!(
                stderr.contains(f),
                "`bedpose {verb}`: expected `{f}` in: {stderr}"
            );
        }
    }
}

/// The tiny study in a fresh temporary folder.
fn tiny() -> (tempfile::TempDir, PathBuf) {
    let t = tempfile::tempdir().unwrap();
    let ds = t.path().join("ds");
    simulate_tiny(&ds, &[]);
    (t, ds)
}

fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex::encode(Sha256::digest(bytes))
}

/// Make the manifest record the current sha256 of `p<id>.npz` (as a hostile dataset would).
fn accept_in_manifest(ds: &Path, id: u32, old_sha: &str) {
    let new = sha256_hex(&std::fs::read(ds.join(ParticipantData::file_name(id))).unwrap());
    let path = ds.join("manifest.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains(old_sha));
    std::fs::write(&path, text.replace(old_sha, &new)).unwrap();
}

fn recorded_sha(ds: &Path, id: u32) -> String {
    Manifest::read(ds)
        .unwrap()
        .participant(id)
        .unwrap()
        .sha256
        .clone()
}

/// The zip CRC-32.
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
        }
    }
    !c
}

/// One member of a hand-made zip file: its name, method (0 stored, 8 deflate), the bytes stored,
/// and the uncompressed size and CRC-32 it declares.
#[derive(Clone)]
struct Entry {
    name: String,
    method: u16,
    data: Vec<u8>,
    size: u32,
    crc: u32,
}

impl Entry {
    fn stored(name: &str, bytes: Vec<u8>) -> Entry {
        Entry {
            name: format!("{name}.npy"),
            method: 0,
            size: bytes.len() as u32,
            crc: crc32(&bytes),
            data: bytes,
        }
    }
}

/// A zip file of `entries` (no zip64, no data descriptors).
fn zip(entries: &[Entry]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut cd = Vec::new();
    for e in entries {
        let offset = out.len() as u32;
        let common = |v: &mut Vec<u8>| {
            v.extend(20u16.to_le_bytes()); // version needed
            v.extend(0u16.to_le_bytes()); // flags
            v.extend(e.method.to_le_bytes());
            v.extend(0u16.to_le_bytes()); // time
            v.extend(0x21u16.to_le_bytes()); // date: 1980-01-01
            v.extend(e.crc.to_le_bytes());
            v.extend((e.data.len() as u32).to_le_bytes());
            v.extend(e.size.to_le_bytes());
            v.extend((e.name.len() as u16).to_le_bytes());
            v.extend(0u16.to_le_bytes()); // extra length
        };
        out.extend(0x0403_4b50u32.to_le_bytes());
        common(&mut out);
        out.extend(e.name.as_bytes());
        out.extend(&e.data);
        cd.extend(0x0201_4b50u32.to_le_bytes());
        cd.extend(20u16.to_le_bytes()); // version made by
        common(&mut cd);
        cd.extend(0u16.to_le_bytes()); // comment length
        cd.extend(0u16.to_le_bytes()); // disk
        cd.extend(0u16.to_le_bytes()); // internal attributes
        cd.extend(0u32.to_le_bytes()); // external attributes
        cd.extend(offset.to_le_bytes());
        cd.extend(e.name.as_bytes());
    }
    let cd_offset = out.len() as u32;
    out.extend(&cd);
    out.extend(0x0605_4b50u32.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((entries.len() as u16).to_le_bytes());
    out.extend((cd.len() as u32).to_le_bytes());
    out.extend(cd_offset.to_le_bytes());
    out.extend(0u16.to_le_bytes());
    out
}

fn npy<A: ndarray_npy::WritableElement, D: ndarray::Dimension>(
    a: &ndarray::Array<A, D>,
) -> Vec<u8> {
    let mut v = Vec::new();
    a.write_npy(&mut v).unwrap();
    v
}

/// The arrays of participant `id` of `ds`, as stored `.npy` members.
fn entries_of(ds: &Path, id: u32) -> Vec<Entry> {
    let m = Manifest::read(ds).unwrap();
    let path = ds.join(ParticipantData::file_name(id));
    let p = bedpose::data::npz::read_participant(&path, id, &m.mat, &m).unwrap();
    let mut v = vec![
        Entry::stored("pressure", npy(&p.pressure)),
        Entry::stored("markers", npy(&p.markers)),
        Entry::stored("bed_angle_deg", npy(&p.bed_angle_deg)),
        Entry::stored("posture", npy(&p.posture)),
        Entry::stored("motion", npy(&p.motion)),
        Entry::stored("subset", npy(&p.subset)),
    ];
    if let Some(j) = &p.joints_true {
        v.push(Entry::stored("joints_true", npy(j)));
    }
    if let Some(c) = &p.contact {
        v.push(Entry::stored("contact", npy(c)));
    }
    v
}

/// Rewrite `p<id>.npz` of `ds` as `entries` with `pressure` in place of the first, and make the
/// manifest record the new file's sha256.
fn replace_pressure(ds: &Path, id: u32, entries: &[Entry], pressure: Entry) {
    let old_sha = recorded_sha(ds, id);
    let mut entries = entries.to_vec();
    entries[0] = pressure;
    std::fs::write(ds.join(ParticipantData::file_name(id)), zip(&entries)).unwrap();
    accept_in_manifest(ds, id, &old_sha);
}

/// A `.npy` header (version 1.0) declaring `shape` (Python tuple text).
fn npy_header(descr: &str, shape: &str) -> Vec<u8> {
    let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    let pad = (64 - (10 + dict.len() + 1) % 64) % 64;
    let mut h = b"\x93NUMPY\x01\x00".to_vec();
    h.extend(((dict.len() + pad + 1) as u16).to_le_bytes());
    h.extend(dict.as_bytes());
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    h
}

/// A bit writer for hand-made deflate streams.
#[derive(Default)]
struct BitWriter {
    out: Vec<u8>,
    acc: u64,
    n: u32,
}

impl BitWriter {
    fn put(&mut self, v: u64, n: u32) {
        self.acc |= v << self.n;
        self.n += n;
        while self.n >= 8 {
            self.out.push(self.acc as u8);
            self.acc >>= 8;
            self.n -= 8;
        }
    }
    /// A Huffman code, most significant bit first.
    fn code(&mut self, c: u32, len: u32) {
        self.put((c.reverse_bits() >> (32 - len)) as u64, len);
    }
    /// Pad to a byte boundary.
    fn align(&mut self) {
        if self.n > 0 {
            self.put(0, 8 - self.n);
        }
    }
}

/// A deflate stream that inflates to `prefix` (in non-final stored blocks) followed by
/// `1 + 258·matches` zeros (one final fixed-Huffman block of a literal 0 and 258-byte matches at
/// distance 1, 13 bits each).
fn deflate_then_zeros(prefix: &[u8], matches: usize) -> Vec<u8> {
    let mut w = BitWriter::default();
    for chunk in prefix.chunks(65_535) {
        w.put(0, 1); // not final
        w.put(0, 2); // stored
        w.align();
        w.put(chunk.len() as u64, 16);
        w.put(!(chunk.len() as u16) as u64, 16);
        w.out.extend(chunk);
    }
    w.put(1, 1); // final
    w.put(1, 2); // fixed Huffman
    w.code(0x30, 8); // literal 0
    for _ in 0..matches {
        w.code(0xC5, 8); // length 258
        w.code(0, 5); // distance 1
    }
    w.code(0, 7); // end of block
    w.align();
    w.out
}

#[test]
fn a_huge_declared_shape_is_refused_before_any_allocation() {
    let (_t, ds) = tiny();
    let entries = entries_of(&ds, 2);
    // Far past MAX_ARRAY_BYTES, and a product that overflows 64 bits.
    for shape in [
        "(1000000000000, 64, 27)",
        "(1099511627776, 1099511627776, 27)",
    ] {
        let mut bytes = npy_header("<f4", shape);
        bytes.extend([0u8; 16]);
        replace_pressure(&ds, 2, &entries, Entry::stored("pressure", bytes));
        refused(
            &ds,
            &[
                "p2.npz",
                "`pressure`",
                shape_text(shape).as_str(),
                "MAX_ARRAY_BYTES",
            ],
        );
    }
    // Within the maximum (276 MB) but not the manifest's frame count, in a 16-byte member.
    let mut bytes = npy_header("<f4", "(40000, 64, 27)");
    bytes.extend([0u8; 16]);
    replace_pressure(&ds, 2, &entries, Entry::stored("pressure", bytes));
    refused(
        &ds,
        &[
            "p2.npz",
            "`pressure`",
            "40000 frames, but the manifest says 38",
        ],
    );
}

/// `(a, b, c)` as the reader prints shapes: `[a, b, c]`.
fn shape_text(tuple: &str) -> String {
    format!("[{}]", &tuple[1..tuple.len() - 1])
}

#[test]
fn a_zip_bomb_of_zeros_is_refused_not_inflated() {
    let (_t, ds) = tiny();
    let entries = entries_of(&ds, 2);
    let legit = entries[0].data.clone();
    // The member declares the legitimate size and CRC, but after the legitimate bytes its
    // stream goes on to 2^30 zeros (6.7 MB of deflate).
    let stream = deflate_then_zeros(&legit, (1 << 30) / 258);
    let bomb = Entry {
        name: "pressure.npy".into(),
        method: 8,
        size: legit.len() as u32,
        crc: crc32(&legit),
        data: stream,
    };
    replace_pressure(&ds, 2, &entries, bomb);
    refused(&ds, &["p2.npz", "`pressure`", "zip bomb"]);
    // A member that declares more than deflate can make of its bytes.
    let bomb = Entry {
        name: "pressure.npy".into(),
        method: 8,
        size: u32::MAX,
        crc: 0,
        data: deflate_then_zeros(&[], 100),
    };
    replace_pressure(&ds, 2, &entries, bomb);
    refused(
        &ds,
        &["p2.npz", "`pressure`", "more than deflate can produce"],
    );
}

/// `pressure` as a deflate member that inflates by `stream` and declares `size` bytes and `crc`.
fn deflated(stream: Vec<u8>, size: usize, crc: u32) -> Entry {
    Entry {
        name: "pressure.npy".into(),
        method: 8,
        size: size as u32,
        crc,
        data: stream,
    }
}

#[test]
fn a_deflate_member_that_inflates_to_more_or_fewer_bytes_than_declared_is_refused() {
    let (_t, ds) = tiny();
    let entries = entries_of(&ds, 2);
    let legit = entries[0].data.clone();
    let (n, crc) = (legit.len(), crc32(&legit));
    // The legitimate bytes, then 1 + 258·4 zeros more: a short stream (within what the reader
    // reads of a member of this size), refused at its first byte past the declared size.
    let more = deflated(deflate_then_zeros(&legit, 4), n, crc);
    replace_pressure(&ds, 2, &entries, more);
    let what = format!("inflates to more than the {n} bytes its zip entry and .npy header declare");
    refused(&ds, &["p2.npz", "`pressure`", &what]);
    // All but the last 100 bytes, then one zero: the stream ends 99 bytes short.
    let fewer = deflated(deflate_then_zeros(&legit[..n - 100], 0), n, crc);
    replace_pressure(&ds, 2, &entries, fewer);
    let what = format!(
        "inflates to only {} of the {n} bytes declared (truncated)",
        n - 99
    );
    refused(&ds, &["p2.npz", "`pressure`", &what]);
}

#[test]
fn a_member_whose_crc_does_not_match_is_refused() {
    let (_t, ds) = tiny();
    let entries = entries_of(&ds, 2);
    let legit = entries[0].data.clone();
    let n = legit.len();
    // Deflated: the declared number of bytes, and a CRC-32 that is not theirs.
    let mut made = legit[..n - 1].to_vec();
    made.push(0);
    let bad = deflated(deflate_then_zeros(&legit[..n - 1], 0), n, !crc32(&made));
    replace_pressure(&ds, 2, &entries, bad);
    refused(&ds, &["p2.npz", "`pressure`", "CRC-32 mismatch"]);
    // Stored: one byte of the data changed after the CRC was taken.
    let mut stored = Entry::stored("pressure", legit.clone());
    stored.data[n - 2] ^= 0x01;
    replace_pressure(&ds, 2, &entries, stored);
    refused(&ds, &["p2.npz", "`pressure`", "CRC-32 mismatch"]);
}

#[test]
fn a_tampered_byte_is_refused_by_its_sha256() {
    let (_t, ds) = tiny();
    let path = ds.join("p3.npz");
    let mut bytes = std::fs::read(&path).unwrap();
    let k = bytes.len() / 2;
    bytes[k] ^= 0x01;
    std::fs::write(&path, &bytes).unwrap();
    let recorded = recorded_sha(&ds, 3);
    let actual = sha256_hex(&bytes);
    refused(
        &ds,
        &["p3.npz", "sha256", &recorded, &actual, "does not match"],
    );
}

#[test]
fn a_manifest_whose_mat_overflows_is_refused() {
    let (_t, ds) = tiny();
    let path = ds.join("manifest.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    assert!(text.contains("rows = 64\ncols = 27\n"));
    for (mat, reason) in [
        ("rows = 4294967296\ncols = 4294967296\n", "overflows"),
        ("rows = 100000\ncols = 100000\n", "MAX_MAT_TAXELS"),
    ] {
        std::fs::write(&path, text.replace("rows = 64\ncols = 27\n", mat)).unwrap();
        refused(&ds, &["manifest.toml", "`mat.rows`", reason]);
    }
}

#[test]
fn a_truncated_npz_is_refused() {
    let (_t, ds) = tiny();
    let path = ds.join("p4.npz");
    let old_sha = recorded_sha(&ds, 4);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    accept_in_manifest(&ds, 4, &old_sha);
    refused(&ds, &["p4.npz", "truncated"]);
}

#[test]
fn a_verified_cache_that_lies_does_not_hide_a_changed_file() {
    let (_t, ds) = tiny();
    // The first load records what it verified.
    let cache = ds.join(bedpose::data::VERIFIED_FILE);
    assert!(!cache.exists(), "`simulate` writes no {}", cache.display());
    let (code, _, stderr) = bedpose_limited(&["inspect".as_ref(), ds.as_os_str()]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(cache.is_file(), "`inspect` wrote no {}", cache.display());
    let said = std::fs::read_to_string(&cache).unwrap();
    assert!(said.contains("p5.npz"), "{said}");
    // p5.npz changes size; its mtime is put back, and the cache is put back to what it said
    // about the old file.
    let path = ds.join("p5.npz");
    let mtime = std::fs::metadata(&path).unwrap().modified().unwrap();
    let mut bytes = std::fs::read(&path).unwrap();
    bytes.extend([0u8; 7]);
    std::fs::write(&path, &bytes).unwrap();
    std::fs::File::options()
        .write(true)
        .open(&path)
        .unwrap()
        .set_modified(mtime)
        .unwrap();
    std::fs::write(&cache, &said).unwrap();
    let recorded = recorded_sha(&ds, 5);
    refused(&ds, &["p5.npz", "sha256", &recorded, "does not match"]);
    // A cache that describes the changed file exactly, with the changed file's sha256, is not
    // trusted either: only the manifest's sha256 can be skipped.
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        let m = std::fs::metadata(&path).unwrap();
        let mtime_ns = m
            .modified()
            .unwrap()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let ctime_ns = m.ctime() as i128 * 1_000_000_000 + m.ctime_nsec() as i128;
        let lie: String = said
            .lines()
            .map(|l| {
                if l.starts_with("p5.npz ") {
                    format!(
                        "p5.npz {} {mtime_ns} {ctime_ns} {} {}\n",
                        m.len(),
                        m.ino(),
                        sha256_hex(&bytes)
                    )
                } else {
                    format!("{l}\n")
                }
            })
            .collect();
        std::fs::write(&cache, lie).unwrap();
        refused(&ds, &["p5.npz", "sha256", &recorded, "does not match"]);
    }
}

#[test]
fn verify_passes_a_clean_dataset_and_refuses_what_is_not_one() {
    let (t, ds) = tiny();
    let (code, stdout, stderr) = bedpose_limited(&["verify".as_ref(), ds.as_os_str()]);
    assert_eq!(code, Some(0), "{stderr}");
    assert!(stdout.contains(&format!("ok {}", ds.display())), "{stdout}");
    // A folder that is not a dataset, and one that does not exist.
    let plain = t.path().join("plain");
    std::fs::create_dir(&plain).unwrap();
    let (code, _, stderr) = bedpose_limited(&["verify".as_ref(), plain.as_os_str()]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("plain") && stderr.contains("not a dataset"),
        "{stderr}"
    );
    let missing = t.path().join("missing");
    let (code, _, stderr) = bedpose_limited(&["verify".as_ref(), missing.as_os_str()]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("missing") && stderr.contains("does not exist"),
        "{stderr}"
    );
    // Several folders: every problem on its own line, and the clean one still passes.
    let old_sha = recorded_sha(&ds, 6);
    let p6 = ds.join("p6.npz");
    let bytes = std::fs::read(&p6).unwrap();
    std::fs::write(&p6, &bytes[..bytes.len() - 3]).unwrap();
    std::fs::write(ds.join("p99.npz"), "stray").unwrap();
    let (_t2, clean) = tiny();
    let (code, stdout, stderr) = bedpose_limited(&[
        "verify".as_ref(),
        ds.as_os_str(),
        clean.as_os_str(),
        plain.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stdout.contains(&format!("ok {}", clean.display())),
        "{stdout}"
    );
    let lines: Vec<&str> = stderr.lines().collect();
    let has = |a: &str, b: &str| lines.iter().any(|l| l.contains(a) && l.contains(b));
    assert!(has("p6.npz", &old_sha), "{stderr}");
    assert!(has("p6.npz", "truncated"), "{stderr}");
    assert!(has("p99.npz", "does not list"), "{stderr}");
    assert!(has("plain", "not a dataset"), "{stderr}");
    assert!(stderr.contains("4 problems in 2 of 3 folders"), "{stderr}");
}

/// Make a FIFO at `path` (replacing a file there).
fn mkfifo(path: &Path) {
    let _ = std::fs::remove_file(path);
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(
        unsafe { libc::mkfifo(c.as_ptr(), 0o644) },
        0,
        "mkfifo {path:?}"
    );
}

#[test]
fn fifos_where_files_belong_are_refused_without_blocking() {
    // A FIFO's open waits for a writer and `/dev/zero` never ends: each reader of outside files
    // must refuse them at once (the 20 s deadline of `bedpose_limited` fails a hang).
    let (_t, ds) = tiny();
    let npz = ds.join(ParticipantData::file_name(4));
    mkfifo(&npz);
    refused(&ds, &["p4.npz", "not a regular file"]);

    let (_t2, ds2) = tiny();
    mkfifo(&ds2.join("manifest.toml"));
    let (code, _, err) = bedpose_limited(&["inspect".as_ref(), ds2.as_os_str()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("manifest.toml") && err.contains("not a regular file"),
        "{err}"
    );

    let t = tempfile::tempdir().unwrap();
    let fifo = t.path().join("common.toml");
    mkfifo(&fifo);
    for (name, text) in [
        ("fifo-include.toml", Some("include = \"common.toml\"\n")),
        ("zero-include.toml", Some("include = \"/dev/zero\"\n")),
        ("common.toml", None), // the FIFO itself, as the spec
    ] {
        let spec = t.path().join(name);
        if let Some(text) = text {
            std::fs::write(&spec, text).unwrap();
        }
        let (code, _, err) = bedpose_limited(&["plan".as_ref(), spec.as_os_str()]);
        assert_eq!(code, Some(2), "{name}: {err}");
        assert!(err.contains("not a regular file"), "{name}: {err}");
    }

    let src = t.path().join("original");
    std::fs::create_dir(&src).unwrap();
    std::fs::create_dir_all(src.join("subject_4/p_files")).unwrap();
    mkfifo(&src.join("subject_4/p_files/trainval_4rlh1.p"));
    let out = t.path().join("imported");
    let (code, _, err) = bedpose_limited(&[
        "import-original".as_ref(),
        src.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("trainval_4rlh1.p") && err.contains("not a regular file"),
        "{err}"
    );
}
