//! Tests of the pickle reader: real cPickle output, every opcode family, and the limits.

use super::text::long_from_le;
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
        b'U', 2, b'x', b'y', b'X', 2, 0, 0, 0, 0xc3, 0xa9, b'K', 1, b'K', 2, b'K', 3, 0x87, b'q',
        3, b'e',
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
    assert!(
        err(b"cnumpy.core.multiarray\nscalar\n(cnumpy\ndtype\n(S'f8'\nI0\nI1\ntRS'ab'\ntR.")
            .contains("has 2 bytes, expected 8")
    );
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
    let v = load(
        b"(I1\nI10\nF1.0\nI11\nI01\nI12\nVk\nI1\nS'k'\nI2\n(I1\nS'a'\ntI3\n(F1.0\nS'a'\ntI4\nd.",
    )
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
