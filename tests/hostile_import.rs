//! `bedpose import-original` on hostile inputs: each pickle below is built here, written as
//! `subject_9/p_files/trainval_1rlh1.p` (or a hostile name), and imported by the real binary
//! under a 1 GiB address-space limit and a 20 s time limit. Every one must end with exit 2 and
//! a message naming the file, the byte offset (or key) and the reason — never a panic, abort,
//! stack overflow, out-of-memory kill or hang. Then `--force`: it never deletes its source, and a
//! `kill -9` at any point leaves the old or the new dataset complete.

use crate::util::{exe, run_limited, Limited, Limits};
use std::ffi::OsStr;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Address-space limit of each run (KiB, for `ulimit -v`).
const MEMORY_LIMIT_KIB: u64 = 1 << 20;
/// Time limit of each run; a run that needs killing fails its test.
const TIME_LIMIT: Duration = Duration::from_secs(20);
/// The test hook of src/cli/import_original.rs.
const PAUSE_ENV: &str = "BEDPOSE_IMPORT_PAUSE_AT";
const FILE: &str = "subject_9/p_files/trainval_1rlh1.p";

// ---- pickles (protocol 2, built opcode by opcode) -------------------------------------------

fn short_key(p: &mut Vec<u8>, k: &str) {
    p.push(b'U');
    p.push(k.len() as u8);
    p.extend(k.as_bytes());
}

/// A list of `n` floats `v`: MARK, BINFLOAT…, LIST.
fn floats(p: &mut Vec<u8>, n: usize, v: f64) {
    p.push(b'(');
    for _ in 0..n {
        p.push(b'G');
        p.extend(v.to_be_bytes());
    }
    p.push(b'l');
}

/// A valid recorded-format dict of `frames` images (84×47 zeros), markers and bed angles.
fn valid_pickle(frames: usize, value: f64) -> Vec<u8> {
    let mut p = vec![0x80, 2, b'}', b'('];
    short_key(&mut p, "images");
    p.push(b'(');
    for _ in 0..frames {
        floats(&mut p, 3948, value);
    }
    p.push(b'l');
    short_key(&mut p, "markers_xyz_m");
    p.push(b'(');
    for _ in 0..frames {
        floats(&mut p, 30, 0.25);
    }
    p.push(b'l');
    short_key(&mut p, "bed_angle_deg");
    floats(&mut p, frames, 0.0);
    p.extend([b'u', b'.']);
    p
}

/// A source folder `dir` holding `bytes` at `dir/<rel>`.
fn source(dir: &Path, rel: &str, bytes: &[u8]) -> PathBuf {
    let path = dir.join(rel);
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    std::fs::write(&path, bytes).unwrap();
    dir.to_path_buf()
}

// ---- running the binary ---------------------------------------------------------------------

/// `bedpose import-original <src> --out <out> [--force]` under the memory and time limits; a
/// run past the deadline fails the test (a hang).
fn import_limited(src: &Path, out: &Path, force: bool) -> Limited {
    let mut args: Vec<&OsStr> = vec!["import-original".as_ref(), src.as_os_str()];
    args.extend(["--out".as_ref(), out.as_os_str()]);
    if force {
        args.push("--force".as_ref());
    }
    let limits = Limits {
        memory_kib: MEMORY_LIMIT_KIB,
        timeout: TIME_LIMIT,
    };
    let (stdout, stderr) = (
        out.with_extension("stdout.txt"),
        out.with_extension("stderr.txt"),
    );
    let logs = (stdout.as_path(), stderr.as_path());
    let r = run_limited(&args, logs, limits, |c| {
        c.env_remove(PAUSE_ENV);
    });
    assert!(!r.hung, "{}: {}", src.display(), r.ending());
    r
}

fn describe(status: &ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exit code {c}"),
        (None, Some(s)) => format!("killed by signal {s} (abort, stack overflow or out of memory)"),
        _ => format!("{status:?}"),
    }
}

/// Import `src` (fresh `--out`) and expect exit 2 with every fragment in stderr; nothing written.
fn refused(src: &Path, fragments: &[&str]) -> Limited {
    let out = src.parent().unwrap().join("ds");
    let r = import_limited(src, &out, false);
    assert_eq!(
        r.code,
        Some(2),
        "{}: {}\nstderr: {}",
        src.display(),
        r.ending(),
        tail(&r.stderr)
    );
    for f in fragments {
        assert!(
            r.stderr.contains(f),
            "expected `{f}` in the message: {}",
            tail(&r.stderr)
        );
    }
    assert!(!out.exists(), "--out was written");
    r
}

fn tail(s: &str) -> &str {
    let cut = s.len().saturating_sub(4000);
    let cut = (cut..=s.len()).find(|&i| s.is_char_boundary(i)).unwrap();
    &s[cut..]
}

// ---- one test per class of hostile input ---------------------------------------------------

#[test]
fn sparse_memo_ids_are_refused() {
    // LONG_BINPUT 4096, 8192, …: a reader that sizes its memo table by the id grows without bound.
    let tmp = tempfile::tempdir().unwrap();
    let mut p = vec![0x80, 2, b'N'];
    for k in 1..=200_000u32 {
        p.push(b'r');
        p.extend((k * 4096).to_le_bytes());
    }
    p.push(b'.');
    let src = source(&tmp.path().join("a"), FILE, &p);
    refused(
        &src,
        &[
            FILE,
            "byte 3",
            "LONG_BINPUT",
            "memo id 4096",
            "MAX_MEMO_SKIPPED_IDS",
        ],
    );
    // Dense ids are fine up to the skip budget; then a GET of an id never stored is refused.
    let p = vec![0x80, 2, b'N', b'q', 1, b'q', 2, b'0', b'h', 7, b'.'];
    let src = source(&tmp.path().join("b"), FILE, &p);
    refused(
        &src,
        &[FILE, "byte 8", "BINGET", "memo id 7 was never stored"],
    );
}

#[test]
fn deep_nesting_is_refused_without_overflowing_the_stack() {
    let tmp = tempfile::tempdir().unwrap();
    // Three million TUPLE1 around an empty tuple: 3 MB of input, 3 million levels.
    let mut p = vec![0x80, 2, b')'];
    p.extend(std::iter::repeat_n(0x85u8, 3_000_000));
    p.push(b'.');
    let src = source(&tmp.path().join("tuples"), FILE, &p);
    refused(&src, &[FILE, "byte 202", "TUPLE1", "MAX_NESTING"]);
    // Half a million lists, each MARK … LIST around the next.
    let n = 500_000;
    let mut p = vec![0x80, 2];
    p.extend(std::iter::repeat_n(b'(', n));
    p.push(b']');
    p.extend(std::iter::repeat_n(b'l', n));
    p.push(b'.');
    let src = source(&tmp.path().join("lists"), FILE, &p);
    refused(
        &src,
        &[
            FILE,
            &format!("byte {}", 2 + n + 1 + 199),
            "LIST",
            "MAX_NESTING",
        ],
    );
    // A chain of 300 000 memoised lists, linked after they were made (each GET i, GET i+1,
    // APPEND, POP): depths measured when a list is filled would be stale, so a list may not
    // change once it lies inside another. The top is the head of the chain.
    let n = 300_000u32;
    let mut p = vec![0x80, 2];
    for i in 0..n {
        p.push(b']');
        p.push(b'r');
        p.extend(i.to_le_bytes());
        p.push(b'0');
    }
    let links_at = p.len();
    for i in 0..n - 1 {
        p.push(b'j');
        p.extend(i.to_le_bytes());
        p.push(b'j');
        p.extend((i + 1).to_le_bytes());
        p.extend([b'a', b'0']);
    }
    p.extend([b'j', 0, 0, 0, 0, b'.']);
    let src = source(&tmp.path().join("chain"), FILE, &p);
    // The second link appends to list 1, which the first link put inside list 0.
    refused(
        &src,
        &[
            FILE,
            &format!("byte {}", links_at + 12 + 10),
            "APPEND",
            "already lies inside another object",
        ],
    );
}

#[test]
fn a_dict_of_600k_keys_builds_in_linear_time() {
    let tmp = tempfile::tempdir().unwrap();
    let n = 600_000;
    let mut p = vec![0x80, 2, b'}'];
    for batch in 0..n / 1000 {
        p.push(b'(');
        for i in 0..1000 {
            short_key(&mut p, &format!("k{:06}", batch * 1000 + i));
            p.extend([b'K', 1]);
        }
        p.push(b'u');
    }
    p.push(b'.');
    let src = source(&tmp.path().join("a"), FILE, &p);
    let r = refused(
        &src,
        &[
            FILE,
            "missing key `images`",
            "`k000000`",
            "600000 keys in all",
        ],
    );
    // A linear scan per insert takes 1.8·10^11 key comparisons; CPython takes well under 1 s.
    assert!(
        r.took < Duration::from_secs(8),
        "600k keys took {:?}",
        r.took
    );
}

#[test]
fn huge_declared_sizes_are_refused_before_allocating() {
    let tmp = tempfile::tempdir().unwrap();
    // _reconstruct(ndarray, (0,), b'b') then BUILD with shape `shape` and 8 bytes of data.
    let array = |shape: &[u8]| {
        let mut p = vec![0x80, 2];
        p.extend(b"cnumpy.core.multiarray\n_reconstruct\ncnumpy\nndarray\n");
        p.extend([b'K', 0, 0x85, b'U', 1, b'b', 0x87, b'R']);
        p.extend([b'(', b'K', 1]);
        p.extend(shape);
        p.extend(b"cnumpy\ndtype\nU\x02f8K\x00K\x01\x87R");
        p.extend(b"(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb");
        p.extend([0x89, b'U', 8]);
        p.extend(1.5f64.to_le_bytes());
        p.extend([b't', b'b', b'.']);
        p
    };
    let long1 = |v: u64| {
        let mut b = vec![0x8a, 9];
        b.extend(v.to_le_bytes());
        b.push(0);
        b
    };
    // (2^40, 2^40): the product does not fit in 64 bits.
    let mut shape = long1(1 << 40);
    shape.extend(long1(1 << 40));
    shape.push(0x86);
    let src = source(&tmp.path().join("a"), FILE, &array(&shape));
    refused(&src, &[FILE, "BUILD", "shape", "MAX_ARRAY_ELEMENTS"]);
    // (2^31,): fits, but above the limit.
    let mut shape = long1(1 << 31);
    shape.push(0x85);
    let src = source(&tmp.path().join("b"), FILE, &array(&shape));
    refused(&src, &[FILE, "BUILD", "2147483648", "MAX_ARRAY_ELEMENTS"]);
    // (3,) with 8 bytes of data: within limits, but the data does not match.
    let src = source(&tmp.path().join("c"), FILE, &array(&[b'K', 3, 0x85]));
    refused(&src, &[FILE, "needs 24 bytes, the data has 8"]);
    // BINUNICODE8 / BINBYTES8 declaring 2^62 bytes, BINBYTES of 1 GiB - 1 with three present.
    let mut p = vec![0x80, 4, 0x8d];
    p.extend((1u64 << 62).to_le_bytes());
    p.extend(b"abc.");
    let src = source(&tmp.path().join("d"), FILE, &p);
    refused(
        &src,
        &[
            FILE,
            "byte 2",
            "BINUNICODE8",
            "4611686018427387904",
            "MAX_OBJECT_BYTES",
        ],
    );
    let mut p = vec![0x80, 3, b'B', 0xff, 0xff, 0xff, 0x3f];
    p.extend(b"abc.");
    let src = source(&tmp.path().join("e"), FILE, &p);
    refused(&src, &[FILE, "byte 2", "BINBYTES", "ends inside"]);
}

#[test]
fn frame_counts_in_file_names_cannot_wrap() {
    // 2·(2^63 - 1) twice, plus 2·3, wraps to 2 = the number of images: a reader without checked
    // arithmetic would then push 2^63 frame labels.
    let tmp = tempfile::tempdir().unwrap();
    let name = "trainval_9223372036854775807rlh1_9223372036854775807rlh2_3rlh3.p";
    let rel = format!("subject_9/p_files/{name}");
    let src = source(&tmp.path().join("a"), &rel, &valid_pickle(2, 1.0));
    refused(&src, &[&rel, "9223372036854775807", "MAX_NAME_FRAME_COUNT"]);
    // Beyond 64 bits, too.
    let rel = "subject_9/p_files/trainval_123456789012345678901234567890rll.p";
    let src = source(&tmp.path().join("b"), rel, &valid_pickle(2, 1.0));
    refused(&src, &[rel, "MAX_NAME_FRAME_COUNT"]);
}

#[test]
fn truncated_pickles_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let good = valid_pickle(2, 1.0);
    for (i, cut) in [good.len() / 2, good.len() - 1, 3].into_iter().enumerate() {
        let src = source(&tmp.path().join(format!("c{i}")), FILE, &good[..cut]);
        let r = refused(&src, &[FILE, "byte "]);
        assert!(
            r.stderr.contains("ends inside") || r.stderr.contains("truncated"),
            "{}",
            tail(&r.stderr)
        );
    }
    // The uncut pickle imports (the builder is right, so the refusals above are the cuts').
    let src = source(&tmp.path().join("whole"), FILE, &good);
    let out = tmp.path().join("whole_ds");
    let r = import_limited(&src, &out, false);
    assert!(r.success(), "{}", tail(&r.stderr));
    let d = bedpose::data::Dataset::load(&out).expect("load");
    assert_eq!(d.participant(9).unwrap().n_frames(), 2);
}

// ---- --force --------------------------------------------------------------------------------

fn sha256_tree(dir: &Path) -> Vec<(String, String)> {
    use sha2::{Digest, Sha256};
    crate::util::find(dir, |_| true)
        .into_iter()
        .map(|p| {
            let bytes = std::fs::read(&p).unwrap();
            (
                p.strip_prefix(dir).unwrap().display().to_string(),
                hex::encode(Sha256::digest(&bytes)),
            )
        })
        .collect()
}

fn participants(ds: &Path) -> Result<Vec<u32>, String> {
    bedpose::data::Dataset::load(ds)
        .map(|d| d.participants.iter().map(|p| p.id).collect())
        .map_err(|e| e.to_string())
}

#[test]
fn force_refuses_a_source_inside_out() {
    let tmp = tempfile::tempdir().unwrap();
    let first = source(&tmp.path().join("first"), FILE, &valid_pickle(2, 1.0));
    let ds = tmp.path().join("ds");
    assert!(import_limited(&first, &ds, false).success());
    // The source folder inside --out.
    let inner = source(&ds.join("orig"), FILE, &valid_pickle(2, 2.0));
    let before = sha256_tree(&inner);
    let r = import_limited(&inner, &ds, true);
    assert_eq!(r.code, Some(2), "{}", tail(&r.stderr));
    assert!(
        r.stderr.contains(&inner.display().to_string())
            && r.stderr.contains(&format!("--out {}", ds.display()))
            && r.stderr.contains("lies inside --out"),
        "{}",
        r.stderr
    );
    assert_eq!(sha256_tree(&inner), before, "the source changed");
    assert_eq!(participants(&ds), Ok(vec![9]));
    // --out equal to the source.
    let r = import_limited(&inner, &inner, true);
    assert_eq!(r.code, Some(2), "{}", tail(&r.stderr));
    assert!(r.stderr.contains("lies inside --out"), "{}", r.stderr);
    assert_eq!(sha256_tree(&inner), before, "the source changed");
    // A source whose subject folder is a link into --out.
    let linked = tmp.path().join("linked");
    std::fs::create_dir_all(&linked).unwrap();
    std::os::unix::fs::symlink(inner.join("subject_9"), linked.join("subject_9")).unwrap();
    let r = import_limited(&linked, &ds, true);
    assert_eq!(r.code, Some(2), "{}", tail(&r.stderr));
    assert!(
        r.stderr.contains("trainval_1rlh1.p") && r.stderr.contains("lies inside --out"),
        "{}",
        r.stderr
    );
    assert_eq!(sha256_tree(&inner), before, "the source changed");
    assert_eq!(participants(&ds), Ok(vec![9]));
}

/// Spawn `import-original <src> --out <ds> --force`, with the pause hook at `pause` if given.
fn spawn_force(src: &Path, ds: &Path, pause: Option<&str>, log: &Path) -> Child {
    let mut cmd = Command::new(exe());
    cmd.arg("import-original")
        .arg(src)
        .arg("--out")
        .arg(ds)
        .arg("--force")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(File::create(log).unwrap());
    match pause {
        Some(stage) => cmd.env(PAUSE_ENV, stage),
        None => cmd.env_remove(PAUSE_ENV),
    };
    cmd.spawn().expect("spawn bedpose")
}

#[test]
fn kill_9_during_force_leaves_the_old_or_the_new_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let old_src = source(&tmp.path().join("old_src"), FILE, &valid_pickle(2, 1.0));
    let new_src = source(&tmp.path().join("new_src"), FILE, &valid_pickle(2, 3.0));
    source(
        &new_src,
        "subject_10/p_files/trainval_1rlh1.p",
        &valid_pickle(2, 4.0),
    );
    let (old, new) = (vec![9], vec![9, 10]);
    let ds = tmp.path().join("ds");
    let sources = (sha256_tree(&old_src), sha256_tree(&new_src));
    let reset = |ds: &Path| {
        let r = import_limited(&old_src, ds, true);
        assert!(r.success(), "{}", tail(&r.stderr));
        assert_eq!(participants(ds), Ok(old.clone()));
    };
    reset(&ds);
    let log = tmp.path().join("kill.stderr.txt");
    // Deterministic: paused at each stage of import_original::STAGES, then SIGKILL.
    for (stage, expect) in [("read", &old), ("written", &old), ("swapped", &new)] {
        let mut child = spawn_force(&new_src, &ds, Some(stage), &log);
        let start = Instant::now();
        let marker = format!("paused at {stage}");
        while !std::fs::read_to_string(&log)
            .unwrap_or_default()
            .contains(&marker)
        {
            if let Some(status) = child.try_wait().unwrap() {
                panic!(
                    "{stage}: ended ({}) before pausing: {}",
                    describe(&status),
                    std::fs::read_to_string(&log).unwrap_or_default()
                );
            }
            assert!(start.elapsed() < TIME_LIMIT, "{stage}: never paused");
            std::thread::sleep(Duration::from_millis(5));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        assert_eq!(participants(&ds).as_ref(), Ok(expect), "killed at {stage}");
        assert_eq!((sha256_tree(&old_src), sha256_tree(&new_src)), sources);
        if expect == &new {
            reset(&ds);
        }
    }
    // Timed: kills at spread delays hit reading, writing and renaming alike.
    for delay_ms in [0u64, 2, 5, 10, 20, 35, 50, 75, 100, 150, 250] {
        let mut child = spawn_force(&new_src, &ds, None, &log);
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        child.wait().unwrap();
        let got = participants(&ds);
        assert!(
            got.as_ref() == Ok(&old) || got.as_ref() == Ok(&new),
            "killed after {delay_ms} ms: {got:?}"
        );
        assert_eq!((sha256_tree(&old_src), sha256_tree(&new_src)), sources);
        if got.as_ref() == Ok(&new) {
            reset(&ds);
        }
    }
    // An import that runs to the end replaces the dataset and clears what killed runs left.
    let r = import_limited(&new_src, &ds, true);
    assert!(r.success(), "{}", tail(&r.stderr));
    assert_eq!(participants(&ds), Ok(new.clone()));
    let left: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}
