//! numpy's reconstruction hooks: REDUCE of a whitelisted global and BUILD of a dtype or an array.

use std::cell::{Cell, RefCell};
use std::rc::Rc;

use super::limits::{PickleError, MAX_ARRAY_DIMS, MAX_ARRAY_ELEMENTS};
use super::machine::Machine;
use super::obj::{Global, Obj};
use super::value::{DType, NdArray, NdScalar, ScalarValue};

impl Machine<'_> {
    /// REDUCE: call the whitelisted global `func` on `args`, as numpy's hooks would.
    pub(super) fn reduce(&mut self, func: Obj, args: Obj, at: usize) -> Result<Obj, PickleError> {
        let op = b'R';
        let g = match func {
            Obj::Global(g) => g,
            other => {
                return Err(self.bad(
                    at,
                    op,
                    format!(
                        "REDUCE of a {} is not allowed (only whitelisted numpy hooks)",
                        other.type_name()
                    ),
                ))
            }
        };
        let Obj::Tuple(args) = args else {
            return Err(self.bad(
                at,
                op,
                format!(
                    "arguments of {} must be a tuple, got {}",
                    g.name(),
                    args.type_name()
                ),
            ));
        };
        let args = &args.items;
        let wrong =
            |m: &Self, what: &str| m.bad(at, op, format!("{}: arguments must be {what}", g.name()));
        match g {
            Global::Reconstruct => match &args[..] {
                [Obj::Global(Global::NdArrayType), Obj::Tuple(_), Obj::Bytes(_) | Obj::Str(_)] => {
                    Ok(Obj::Array(Rc::new(RefCell::new(None))))
                }
                _ => Err(wrong(self, "(numpy.ndarray, shape, typecode)")),
            },
            Global::DTypeType => match &args[..] {
                [descr, ..] if args.len() <= 3 => {
                    let descr = descr
                        .as_text()
                        .ok_or_else(|| wrong(self, "(type string, align, copy)"))?;
                    let d = DType::parse(&descr).map_err(|m| self.bad(at, op, m))?;
                    Ok(Obj::DType(Rc::new(Cell::new(d))))
                }
                _ => Err(wrong(self, "(type string, align, copy)")),
            },
            Global::Scalar => match &args[..] {
                [Obj::DType(d), raw] => {
                    let d = d.get();
                    let raw: &[u8] = match raw {
                        Obj::Bytes(b) => b,
                        _ => return Err(wrong(self, "(dtype, bytes)")),
                    };
                    if raw.len() != d.size {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "numpy scalar of dtype {} has {} bytes, expected {}",
                                d.name(),
                                raw.len(),
                                d.size
                            ),
                        ));
                    }
                    Ok(Obj::Scalar(NdScalar {
                        dtype: d,
                        value: d.decode(raw),
                    }))
                }
                _ => Err(wrong(self, "(dtype, bytes) of a bool/int/float dtype")),
            },
            Global::CodecsEncode => match &args[..] {
                [Obj::Str(s), Obj::Str(enc)]
                    if matches!(&**enc, "latin1" | "latin-1" | "iso-8859-1" | "iso8859-1") =>
                {
                    let b: Option<Vec<u8>> =
                        s.chars().map(|c| u8::try_from(c as u32).ok()).collect();
                    let b = b.ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            "_codecs.encode: a character above U+00FF cannot be latin-1",
                        )
                    })?;
                    Ok(Obj::Bytes(b.into()))
                }
                _ => Err(wrong(self, "(str, 'latin1')")),
            },
            Global::Bytes => match &args[..] {
                [] => Ok(Obj::Bytes(Rc::from(Vec::new()))),
                _ => Err(wrong(self, "() (only the empty bytes object)")),
            },
            Global::NdArrayType => {
                Err(self.bad(at, op, "calling numpy.ndarray directly is not allowed"))
            }
        }
    }

    /// BUILD: give a numpy dtype or array made by REDUCE its state.
    pub(super) fn build(&mut self, obj: &Obj, state: Obj, at: usize) -> Result<(), PickleError> {
        let op = b'b';
        match obj {
            Obj::DType(d) => self.build_dtype(d, state, at),
            Obj::Array(a) => self.build_array(a, state, at),
            other => Err(self.bad(
                at,
                op,
                format!(
                    "BUILD on a {} is not allowed (only numpy arrays and dtypes)",
                    other.type_name()
                ),
            )),
        }
    }

    /// BUILD of a numpy dtype: its byte order (structured dtypes are refused).
    fn build_dtype(&self, d: &Cell<DType>, state: Obj, at: usize) -> Result<(), PickleError> {
        let op = b'b';
        let Obj::Tuple(st) = &state else {
            return Err(self.bad(at, op, "numpy dtype state must be a tuple"));
        };
        let st = &st.items;
        if !(8..=9).contains(&st.len()) || !matches!(st[0].as_int(), Some(3 | 4)) {
            return Err(self.bad(at, op, "numpy dtype state must be (3 or 4, byteorder, None, None, None, elsize, alignment, flags[, metadata])"));
        }
        let mut dt = d.get();
        match st[1].as_text().as_deref() {
            Some("<" | "=" | "|") => dt.big_endian = false,
            Some(">") => dt.big_endian = true,
            _ => return Err(self.bad(at, op, "numpy dtype byte order must be one of < > = |")),
        }
        if !matches!((&st[2], &st[3], &st[4]), (Obj::None, Obj::None, Obj::None)) {
            return Err(self.bad(
                at,
                op,
                "structured or sub-array numpy dtypes are not supported",
            ));
        }
        d.set(dt);
        Ok(())
    }

    /// BUILD of a numpy array: its shape, dtype, order and data, checked before allocating.
    fn build_array(
        &self,
        a: &RefCell<Option<NdArray>>,
        state: Obj,
        at: usize,
    ) -> Result<(), PickleError> {
        let op = b'b';
        if a.borrow().is_some() {
            return Err(self.bad(at, op, "numpy array state given twice"));
        }
        let Obj::Tuple(st) = &state else {
            return Err(self.bad(at, op, "numpy array state must be a tuple"));
        };
        let st = &st.items;
        let st: &[Obj] = match st.len() {
            5 if st[0].as_int() == Some(1) => &st[1..],
            4 => &st[..],
            _ => {
                return Err(self.bad(
                    at,
                    op,
                    "numpy array state must be (1, shape, dtype, fortran, data)",
                ))
            }
        };
        let (Obj::Tuple(shape), Obj::DType(dt)) = (&st[0], &st[1]) else {
            return Err(self.bad(
                at,
                op,
                "numpy array state must be (1, shape, dtype, fortran, data)",
            ));
        };
        let dt = dt.get();
        let fortran = st[2]
            .as_int()
            .ok_or_else(|| self.bad(at, op, "numpy array fortran flag must be a bool"))?
            != 0;
        let raw: &[u8] = match &st[3] {
            Obj::Bytes(b) => b,
            Obj::List(_) => return Err(self.bad(at, op, "numpy object arrays are not supported")),
            other => {
                return Err(self.bad(
                    at,
                    op,
                    format!("numpy array data must be bytes, got {}", other.type_name()),
                ))
            }
        };
        if shape.items.len() > MAX_ARRAY_DIMS {
            return Err(self.limit(
                at,
                op,
                format!("a numpy array of {} dimensions", shape.items.len()),
                "MAX_ARRAY_DIMS",
                MAX_ARRAY_DIMS,
                "numpy's own limit",
            ));
        }
        let mut dims = Vec::with_capacity(shape.items.len());
        for s in shape.items.iter() {
            match s.as_int() {
                Some(v) if v >= 0 => dims.push(v as usize),
                _ => {
                    return Err(self.bad(at, op, "numpy array shape must be non-negative integers"))
                }
            }
        }
        // Empty whenever a dimension is 0 (as numpy), else the checked product.
        let n = if dims.contains(&0) {
            Some(0)
        } else {
            dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d))
        };
        if n.is_none_or(|n| n > MAX_ARRAY_ELEMENTS) {
            return Err(self.limit(
                at,
                op,
                format!(
                    "a numpy array of shape {:?} ({} elements)",
                    dims,
                    n.map_or("more than 2^64".into(), |n| n.to_string())
                ),
                "MAX_ARRAY_ELEMENTS",
                MAX_ARRAY_ELEMENTS,
                "the largest recorded array has 3948",
            ));
        }
        let nbytes = n.and_then(|n| n.checked_mul(dt.size));
        if nbytes != Some(raw.len()) {
            return Err(self.bad(
                at,
                op,
                format!(
                    "numpy array of shape {:?} and dtype {} needs {} bytes, the data has {}",
                    dims,
                    dt.name(),
                    nbytes.map_or("too many".into(), |b| b.to_string()),
                    raw.len()
                ),
            ));
        }
        let mut data: Vec<ScalarValue> = raw.chunks_exact(dt.size).map(|c| dt.decode(c)).collect();
        if fortran && dims.len() > 1 && !data.is_empty() {
            data = fortran_to_c(&data, &dims);
        }
        *a.borrow_mut() = Some(NdArray {
            dtype: dt,
            shape: dims,
            data,
        });
        Ok(())
    }
}

/// Reorder column-major data of shape `dims` into row-major.
fn fortran_to_c(data: &[ScalarValue], dims: &[usize]) -> Vec<ScalarValue> {
    let mut fstride = vec![1usize; dims.len()];
    for k in 1..dims.len() {
        fstride[k] = fstride[k - 1] * dims[k - 1];
    }
    let mut out = Vec::with_capacity(data.len());
    let mut idx = vec![0usize; dims.len()];
    for _ in 0..data.len() {
        let off: usize = idx.iter().zip(&fstride).map(|(i, s)| i * s).sum();
        out.push(data[off]);
        for k in (0..dims.len()).rev() {
            idx[k] += 1;
            if idx[k] < dims[k] {
                break;
            }
            idx[k] = 0;
        }
    }
    out
}
