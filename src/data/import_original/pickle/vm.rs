//! The opcode loop: each opcode is read and dispatched to the function of its family; an
//! opcode outside the supported subset is refused with its name and byte offset.

use std::cell::RefCell;
use std::rc::Rc;

use super::limits::{PickleError, MAX_STACK_OBJECTS};
use super::machine::{opname, Machine};
use super::obj::{Dict, DictMap, Global, Nest, Obj};
use super::text::{escape_decode, long_from_le, parse_int, raw_unicode_escape_decode};

impl Machine<'_> {
    /// Run opcodes up to STOP and return the object it pops.
    pub(super) fn run(&mut self) -> Result<Obj, PickleError> {
        loop {
            let at = self.pos;
            let Some(&op) = self.data.get(self.pos) else {
                return Err(PickleError::Truncated {
                    pos: at,
                    what: "the pickle: no STOP opcode".into(),
                });
            };
            self.pos += 1;
            // Every opcode adds at most one object or frame, so this bounds them all.
            if self.stack.len() + self.meta_items >= MAX_STACK_OBJECTS {
                return Err(self.limit(
                    at,
                    op,
                    "the objects on the stack and in MARK frames",
                    "MAX_STACK_OBJECTS",
                    MAX_STACK_OBJECTS,
                    "picklers keep the stack small",
                ));
            }
            if let Some(top) = self.step(at, op)? {
                return Ok(top);
            }
        }
    }

    /// Execute the opcode `op` read at byte `at`; the pickled object once it is STOP.
    fn step(&mut self, at: usize, op: u8) -> Result<Option<Obj>, PickleError> {
        match op {
            0x80 | 0x95 | b'.' | b'(' | b'0' | b'1' | b'2' => return self.stack_op(at, op),
            b'N' | 0x88 | 0x89 | b'I' | b'L' | b'J' | b'K' | b'M' | 0x8a | 0x8b | b'F' | b'G' => {
                self.number_op(at, op)?
            }
            b'S' | b'T' | b'U' | b'B' | b'C' | 0x8e | b'V' | b'X' | 0x8c | 0x8d => {
                self.string_op(at, op)?
            }
            b')' | b't' | 0x85..=0x87 | b']' | b'l' | b'}' | b'd' => self.build_op(at, op)?,
            b'a' | b'e' | b's' | b'u' => self.fill_op(at, op)?,
            b'p' | b'q' | b'r' | 0x94 | b'g' | b'h' | b'j' => self.memo_op(at, op)?,
            b'c' | 0x93 | b'R' | b'b' => self.global_op(at, op)?,
            _ => return Err(refused(at, op)),
        }
        Ok(None)
    }

    /// Framing, STOP and the stack: PROTO, FRAME, STOP, MARK, POP, POP_MARK, DUP. Returns the
    /// pickled object at STOP.
    fn stack_op(&mut self, at: usize, op: u8) -> Result<Option<Obj>, PickleError> {
        match op {
            0x80 => {
                let v = self.u8_arg(at, op)?;
                if v > 4 {
                    return Err(PickleError::Refused {
                        pos: at,
                        opcode: "PROTO".into(),
                        why: format!(
                            "protocol {v} is not supported (0–4; re-save with protocol=2)"
                        ),
                    });
                }
            }
            0x95 => {
                // FRAME: a buffering hint of protocol 4; the opcodes inside are read as usual.
                self.u64_arg(at, op)?;
            }
            b'.' => {
                let top = self.pop(at, op)?;
                if !self.stack.is_empty() || !self.metastack.is_empty() {
                    return Err(self.bad(
                        at,
                        op,
                        format!(
                            "{} objects and {} MARKs left on the stack",
                            self.stack.len(),
                            self.metastack.len()
                        ),
                    ));
                }
                return Ok(Some(top));
            }
            b'(' => {
                let s = std::mem::take(&mut self.stack);
                self.meta_items += s.len() + 1;
                self.metastack.push(s);
            }
            b'0' => {
                if self.stack.pop().is_none() {
                    self.pop_mark(at, op)?;
                }
            }
            b'1' => {
                self.pop_mark(at, op)?;
            }
            b'2' => {
                let t = self.top(at, op)?.clone();
                self.stack.push(t);
            }
            _ => return Err(refused(at, op)),
        }
        Ok(None)
    }

    /// None, bools, ints and floats.
    fn number_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b'N' => self.stack.push(Obj::None),
            0x88 => self.stack.push(Obj::Bool(true)),
            0x89 => self.stack.push(Obj::Bool(false)),
            b'I' => {
                let line = self.line(at, op)?;
                let v = match line {
                    b"00" => Obj::Bool(false),
                    b"01" => Obj::Bool(true),
                    _ => Obj::Int(parse_int(line).ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            format!(
                                "`{}` is not a 64-bit integer",
                                String::from_utf8_lossy(line)
                            ),
                        )
                    })?),
                };
                self.stack.push(v);
            }
            b'L' => {
                let line = self.line(at, op)?;
                let digits = line.strip_suffix(b"L").unwrap_or(line);
                let v = parse_int(digits).ok_or_else(|| {
                    self.bad(
                        at,
                        op,
                        format!(
                            "`{}` is not a 64-bit integer",
                            String::from_utf8_lossy(line)
                        ),
                    )
                })?;
                self.stack.push(Obj::Int(v));
            }
            b'J' => {
                let v = self.i32_arg(at, op)?;
                self.stack.push(Obj::Int(v as i64));
            }
            b'K' => {
                let v = self.u8_arg(at, op)?;
                self.stack.push(Obj::Int(v as i64));
            }
            b'M' => {
                let v = self.u16_arg(at, op)?;
                self.stack.push(Obj::Int(v as i64));
            }
            0x8a | 0x8b => {
                let n = if op == 0x8a {
                    self.u8_arg(at, op)? as i64
                } else {
                    self.i32_arg(at, op)? as i64
                };
                if n < 0 {
                    return Err(self.bad(at, op, "negative byte count"));
                }
                let n = self.len_arg(n as u64, at, op)?;
                let b = self.take(n, at, op)?;
                let v = long_from_le(b).ok_or_else(|| {
                    self.bad(
                        at,
                        op,
                        format!("a {n}-byte integer does not fit in 64 bits"),
                    )
                })?;
                self.stack.push(Obj::Int(v));
            }
            b'F' => {
                let line = self.line(at, op)?;
                let v = std::str::from_utf8(line)
                    .ok()
                    .and_then(|s| s.trim().parse::<f64>().ok())
                    .ok_or_else(|| {
                        self.bad(
                            at,
                            op,
                            format!("`{}` is not a float", String::from_utf8_lossy(line)),
                        )
                    })?;
                self.stack.push(Obj::Float(v));
            }
            b'G' => {
                let b = self.take(8, at, op)?;
                self.stack.push(Obj::Float(f64::from_be_bytes(
                    b.try_into().expect("8 bytes"),
                )));
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }

    /// Byte strings and text.
    fn string_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b'S' => {
                let line = self.line(at, op)?;
                let inner = match line {
                    [q, inner @ .., q2] if q == q2 && (*q == b'\'' || *q == b'"') => inner,
                    _ => return Err(self.bad(at, op, "the STRING argument must be quoted")),
                };
                let b = escape_decode(inner).map_err(|m| self.bad(at, op, m))?;
                self.stack.push(Obj::Bytes(b.into()));
            }
            b'T' | b'U' | b'B' | b'C' | 0x8e => {
                let n: u64 = match op {
                    b'T' => {
                        let n = self.i32_arg(at, op)?;
                        if n < 0 {
                            return Err(self.bad(at, op, "negative byte count"));
                        }
                        n as u64
                    }
                    b'B' => self.u32_arg(at, op)? as u64,
                    0x8e => self.u64_arg(at, op)?,
                    _ => self.u8_arg(at, op)? as u64,
                };
                let n = self.len_arg(n, at, op)?;
                let b = self.take(n, at, op)?;
                self.stack.push(Obj::Bytes(b.into()));
            }
            b'V' => {
                let line = self.line(at, op)?;
                let s = raw_unicode_escape_decode(line).map_err(|m| self.bad(at, op, m))?;
                self.stack.push(Obj::Str(s.into()));
            }
            b'X' | 0x8c | 0x8d => {
                let n: u64 = match op {
                    b'X' => self.u32_arg(at, op)? as u64,
                    0x8d => self.u64_arg(at, op)?,
                    _ => self.u8_arg(at, op)? as u64,
                };
                let n = self.len_arg(n, at, op)?;
                let b = self.take(n, at, op)?;
                let s = std::str::from_utf8(b).map_err(|_| self.bad(at, op, "not valid UTF-8"))?;
                self.stack.push(Obj::Str(s.into()));
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }

    /// New tuples, lists and dicts.
    fn build_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b')' => {
                let t = self.new_tuple(at, op, Vec::new())?;
                self.stack.push(t);
            }
            b't' => {
                let items = self.pop_mark(at, op)?;
                let t = self.new_tuple(at, op, items)?;
                self.stack.push(t);
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                if self.stack.len() < n {
                    return Err(self.bad(at, op, format!("needs {n} objects on the stack")));
                }
                let items = self.stack.split_off(self.stack.len() - n);
                let t = self.new_tuple(at, op, items)?;
                self.stack.push(t);
            }
            b']' | b'l' => {
                let items = if op == b'l' {
                    self.pop_mark(at, op)?
                } else {
                    Vec::new()
                };
                let l = self.new_list(at, op, items)?;
                self.stack.push(l);
            }
            b'}' | b'd' => {
                let items = if op == b'd' {
                    self.pop_mark(at, op)?
                } else {
                    Vec::new()
                };
                if items.len() % 2 != 0 {
                    return Err(self.bad(at, op, "odd number of items for a dict"));
                }
                let d = Rc::new(Dict {
                    map: RefCell::new(DictMap::default()),
                    nest: Nest::new(1),
                });
                self.grow(at, op, &d.nest, "dict", &items)?;
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    self.dict_set(at, op, &d, k, v)?;
                }
                self.stack.push(Obj::Dict(d));
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }

    /// Items added to the list or dict on top of the stack: APPEND, APPENDS, SETITEM, SETITEMS.
    fn fill_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b'a' => {
                let v = self.pop(at, op)?;
                match self.top(at, op)? {
                    Obj::List(l) => {
                        self.grow(at, op, &l.nest, "list", std::slice::from_ref(&v))?;
                        l.items.borrow_mut().push(v)
                    }
                    other => {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "APPEND to a {} is not allowed (only lists)",
                                other.type_name()
                            ),
                        ))
                    }
                }
            }
            b'e' => {
                let items = self.pop_mark(at, op)?;
                match self.top(at, op)? {
                    Obj::List(l) => {
                        self.grow(at, op, &l.nest, "list", &items)?;
                        l.items.borrow_mut().extend(items)
                    }
                    other => {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "APPENDS to a {} is not allowed (only lists)",
                                other.type_name()
                            ),
                        ))
                    }
                }
            }
            b's' => {
                let v = self.pop(at, op)?;
                let k = self.pop(at, op)?;
                match self.top(at, op)? {
                    Obj::Dict(d) => {
                        let d = d.clone();
                        self.grow(at, op, &d.nest, "dict", &[k.clone(), v.clone()])?;
                        self.dict_set(at, op, &d, k, v)?
                    }
                    other => {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "SETITEM on a {} is not allowed (only dicts)",
                                other.type_name()
                            ),
                        ))
                    }
                }
            }
            b'u' => {
                let items = self.pop_mark(at, op)?;
                if items.len() % 2 != 0 {
                    return Err(self.bad(at, op, "odd number of items"));
                }
                let d = match self.top(at, op)? {
                    Obj::Dict(d) => d.clone(),
                    other => {
                        return Err(self.bad(
                            at,
                            op,
                            format!(
                                "SETITEMS on a {} is not allowed (only dicts)",
                                other.type_name()
                            ),
                        ))
                    }
                };
                self.grow(at, op, &d.nest, "dict", &items)?;
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    self.dict_set(at, op, &d, k, v)?;
                }
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }

    /// The memo: PUT, BINPUT, LONG_BINPUT, MEMOIZE, GET, BINGET, LONG_BINGET.
    fn memo_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b'p' => {
                let line = self.line(at, op)?;
                let id = parse_int(line)
                    .filter(|i| *i >= 0)
                    .ok_or_else(|| self.bad(at, op, "memo id must be a non-negative integer"))?;
                let t = self.top(at, op)?.clone();
                self.memo_put(at, op, id as u64, t)?;
            }
            b'q' | b'r' => {
                let id = if op == b'q' {
                    self.u8_arg(at, op)? as u64
                } else {
                    self.u32_arg(at, op)? as u64
                };
                let t = self.top(at, op)?.clone();
                self.memo_put(at, op, id, t)?;
            }
            0x94 => {
                let t = self.top(at, op)?.clone();
                let id = self.memo.count;
                self.memo_put(at, op, id, t)?;
            }
            b'g' | b'h' | b'j' => {
                let id = match op {
                    b'g' => {
                        let line = self.line(at, op)?;
                        parse_int(line).filter(|i| *i >= 0).ok_or_else(|| {
                            self.bad(at, op, "memo id must be a non-negative integer")
                        })? as u64
                    }
                    b'h' => self.u8_arg(at, op)? as u64,
                    _ => self.u32_arg(at, op)? as u64,
                };
                let v = self
                    .memo
                    .get(id)
                    .ok_or_else(|| self.bad(at, op, format!("memo id {id} was never stored")))?;
                self.stack.push(v);
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }

    /// Globals (only compared against the whitelist) and the numpy hooks: GLOBAL, STACK_GLOBAL,
    /// REDUCE, BUILD.
    fn global_op(&mut self, at: usize, op: u8) -> Result<(), PickleError> {
        match op {
            b'c' => {
                let module = self.text_arg(at, op)?;
                let name = self.text_arg(at, op)?;
                let g = Global::lookup(&module, &name).ok_or(PickleError::Global {
                    pos: at,
                    module,
                    name,
                })?;
                self.stack.push(Obj::Global(g));
            }
            0x93 => {
                let name = self.pop(at, op)?;
                let module = self.pop(at, op)?;
                let (Obj::Str(module), Obj::Str(name)) = (module, name) else {
                    return Err(self.bad(at, op, "module and name must be strings"));
                };
                let g = Global::lookup(&module, &name).ok_or_else(|| PickleError::Global {
                    pos: at,
                    module: module.to_string(),
                    name: name.to_string(),
                })?;
                self.stack.push(Obj::Global(g));
            }
            b'R' => {
                let args = self.pop(at, op)?;
                let func = self.pop(at, op)?;
                let v = self.reduce(func, args, at)?;
                self.stack.push(v);
            }
            b'b' => {
                let state = self.pop(at, op)?;
                let obj = self.top(at, op)?.clone();
                self.build(&obj, state, at)?;
            }
            _ => return Err(refused(at, op)),
        }
        Ok(())
    }
}

/// The refusal of an opcode outside the supported subset (or of no opcode at all).
fn refused(at: usize, op: u8) -> PickleError {
    let why = match op {
        b'P' | b'Q' => "persistent ids are not supported",
        b'i' | b'o' | 0x81 | 0x92 => "building instances of classes is not allowed",
        0x82..=0x84 => "extension registry codes are not supported",
        0x8f..=0x91 => "sets are not part of the supported subset",
        0x96..=0x98 => "protocol-5 buffers are not supported",
        _ => "not a pickle opcode",
    };
    PickleError::Refused {
        pos: at,
        opcode: opname(op),
        why: why.into(),
    }
}
