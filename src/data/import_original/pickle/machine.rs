//! The unpickler's state and its primitives: reading opcode arguments, the stack and MARK
//! frames, building containers within the limits, and the memo.

use std::cell::RefCell;
use std::rc::Rc;

use super::limits::{PickleError, MAX_KEY_BYTES, MAX_NESTING, MAX_OBJECT_BYTES};
use super::obj::{Dict, DictMap, KeyError, List, Memo, Nest, Obj, Tuple};

/// The unpickler: the input, the read position, the stack, the MARK frames and the memo.
pub(super) struct Machine<'a> {
    pub(super) data: &'a [u8],
    pub(super) pos: usize,
    pub(super) stack: Vec<Obj>,
    pub(super) metastack: Vec<Vec<Obj>>,
    /// Objects and frames held by `metastack` (counted against
    /// [`MAX_STACK_OBJECTS`](super::MAX_STACK_OBJECTS)).
    pub(super) meta_items: usize,
    pub(super) memo: Memo,
}

/// The name of opcode `op`, as Python's `pickletools` spells it.
pub(super) fn opname(op: u8) -> String {
    let n = match op {
        b'(' => "MARK",
        b'.' => "STOP",
        b'0' => "POP",
        b'1' => "POP_MARK",
        b'2' => "DUP",
        b'F' => "FLOAT",
        b'I' => "INT",
        b'J' => "BININT",
        b'K' => "BININT1",
        b'L' => "LONG",
        b'M' => "BININT2",
        b'N' => "NONE",
        b'P' => "PERSID",
        b'Q' => "BINPERSID",
        b'R' => "REDUCE",
        b'S' => "STRING",
        b'T' => "BINSTRING",
        b'U' => "SHORT_BINSTRING",
        b'V' => "UNICODE",
        b'X' => "BINUNICODE",
        b'a' => "APPEND",
        b'b' => "BUILD",
        b'c' => "GLOBAL",
        b'd' => "DICT",
        b'}' => "EMPTY_DICT",
        b'e' => "APPENDS",
        b'g' => "GET",
        b'h' => "BINGET",
        b'i' => "INST",
        b'j' => "LONG_BINGET",
        b'l' => "LIST",
        b']' => "EMPTY_LIST",
        b'o' => "OBJ",
        b'p' => "PUT",
        b'q' => "BINPUT",
        b'r' => "LONG_BINPUT",
        b's' => "SETITEM",
        b't' => "TUPLE",
        b')' => "EMPTY_TUPLE",
        b'u' => "SETITEMS",
        b'G' => "BINFLOAT",
        b'B' => "BINBYTES",
        b'C' => "SHORT_BINBYTES",
        0x80 => "PROTO",
        0x81 => "NEWOBJ",
        0x82 => "EXT1",
        0x83 => "EXT2",
        0x84 => "EXT4",
        0x85 => "TUPLE1",
        0x86 => "TUPLE2",
        0x87 => "TUPLE3",
        0x88 => "NEWTRUE",
        0x89 => "NEWFALSE",
        0x8a => "LONG1",
        0x8b => "LONG4",
        0x8c => "SHORT_BINUNICODE",
        0x8d => "BINUNICODE8",
        0x8e => "BINBYTES8",
        0x8f => "EMPTY_SET",
        0x90 => "ADDITEMS",
        0x91 => "FROZENSET",
        0x92 => "NEWOBJ_EX",
        0x93 => "STACK_GLOBAL",
        0x94 => "MEMOIZE",
        0x95 => "FRAME",
        0x96 => "BYTEARRAY8",
        0x97 => "NEXT_BUFFER",
        0x98 => "READONLY_BUFFER",
        _ => return format!("{op:#04x} (unknown)"),
    };
    n.to_string()
}

impl<'a> Machine<'a> {
    pub(super) fn truncated(&self, at: usize, op: u8) -> PickleError {
        PickleError::Truncated {
            pos: at,
            what: format!("the argument of opcode {}", opname(op)),
        }
    }
    pub(super) fn bad(&self, at: usize, op: u8, msg: impl Into<String>) -> PickleError {
        PickleError::Malformed {
            pos: at,
            opcode: opname(op),
            msg: msg.into(),
        }
    }

    pub(super) fn limit(
        &self,
        at: usize,
        op: u8,
        what: impl Into<String>,
        limit: &'static str,
        max: usize,
        why: impl Into<String>,
    ) -> PickleError {
        PickleError::Limit {
            pos: at,
            opcode: opname(op),
            what: what.into(),
            limit,
            max: max as u64,
            why: why.into(),
        }
    }

    pub(super) fn take(&mut self, n: usize, at: usize, op: u8) -> Result<&'a [u8], PickleError> {
        if self.data.len() - self.pos < n {
            return Err(self.truncated(at, op));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    /// A protocol-0 argument: the bytes up to (not including) the next newline.
    pub(super) fn line(&mut self, at: usize, op: u8) -> Result<&'a [u8], PickleError> {
        let rest = &self.data[self.pos..];
        match rest.iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                Ok(&rest[..i])
            }
            None => Err(self.truncated(at, op)),
        }
    }
    pub(super) fn u8_arg(&mut self, at: usize, op: u8) -> Result<u8, PickleError> {
        Ok(self.take(1, at, op)?[0])
    }
    pub(super) fn u16_arg(&mut self, at: usize, op: u8) -> Result<u16, PickleError> {
        let b = self.take(2, at, op)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    pub(super) fn u32_arg(&mut self, at: usize, op: u8) -> Result<u32, PickleError> {
        let b = self.take(4, at, op)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub(super) fn i32_arg(&mut self, at: usize, op: u8) -> Result<i32, PickleError> {
        Ok(self.u32_arg(at, op)? as i32)
    }
    pub(super) fn u64_arg(&mut self, at: usize, op: u8) -> Result<u64, PickleError> {
        let b = self.take(8, at, op)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    /// A declared length: at most [`MAX_OBJECT_BYTES`] and what is left of the input.
    pub(super) fn len_arg(&mut self, n: u64, at: usize, op: u8) -> Result<usize, PickleError> {
        if n > MAX_OBJECT_BYTES as u64 {
            return Err(self.limit(
                at,
                op,
                format!("the declared length {n} bytes"),
                "MAX_OBJECT_BYTES",
                MAX_OBJECT_BYTES,
                "no object of a recorded file comes near it",
            ));
        }
        if n > (self.data.len() - self.pos) as u64 {
            return Err(self.truncated(at, op));
        }
        Ok(n as usize)
    }

    pub(super) fn pop(&mut self, at: usize, op: u8) -> Result<Obj, PickleError> {
        self.stack
            .pop()
            .ok_or_else(|| self.bad(at, op, "the stack is empty"))
    }
    pub(super) fn top(&self, at: usize, op: u8) -> Result<&Obj, PickleError> {
        self.stack
            .last()
            .ok_or_else(|| self.bad(at, op, "the stack is empty"))
    }
    pub(super) fn pop_mark(&mut self, at: usize, op: u8) -> Result<Vec<Obj>, PickleError> {
        let outer = self
            .metastack
            .pop()
            .ok_or_else(|| self.bad(at, op, "no MARK to pop to"))?;
        self.meta_items -= outer.len() + 1;
        Ok(std::mem::replace(&mut self.stack, outer))
    }

    /// The depth of a container of `items`, checked against [`MAX_NESTING`].
    pub(super) fn depth_of(&self, at: usize, op: u8, items: &[Obj]) -> Result<u32, PickleError> {
        let d = 1 + items.iter().map(Obj::depth).max().unwrap_or(0);
        if d as usize > MAX_NESTING {
            return Err(self.limit(
                at,
                op,
                format!("objects nested {d} deep"),
                "MAX_NESTING",
                MAX_NESTING,
                "the recorded files nest 3 deep",
            ));
        }
        Ok(d)
    }
    pub(super) fn new_tuple(&self, at: usize, op: u8, items: Vec<Obj>) -> Result<Obj, PickleError> {
        let depth = self.depth_of(at, op, &items)?;
        items.iter().for_each(Obj::mark_placed);
        Ok(Obj::Tuple(Rc::new(Tuple { items, depth })))
    }
    pub(super) fn new_list(&self, at: usize, op: u8, items: Vec<Obj>) -> Result<Obj, PickleError> {
        let depth = self.depth_of(at, op, &items)?;
        items.iter().for_each(Obj::mark_placed);
        Ok(Obj::List(Rc::new(List {
            items: RefCell::new(items),
            nest: Nest::new(depth),
        })))
    }
    /// Before `items` go into a container: it must not lie inside another object yet (then its
    /// depth could change behind its parents' backs), and its new depth must be within limits.
    pub(super) fn grow(
        &self,
        at: usize,
        op: u8,
        nest: &Nest,
        kind: &str,
        items: &[Obj],
    ) -> Result<(), PickleError> {
        if nest.placed.get() {
            return Err(self.bad(
                at,
                op,
                format!("{} to a {kind} that already lies inside another object (a reference cycle or a shared {kind} changed after use: not supported)", opname(op)),
            ));
        }
        let d = self.depth_of(at, op, items)?.max(nest.depth.get());
        nest.depth.set(d);
        items.iter().for_each(Obj::mark_placed);
        Ok(())
    }
    pub(super) fn dict_set(
        &self,
        at: usize,
        op: u8,
        d: &Dict,
        k: Obj,
        v: Obj,
    ) -> Result<(), PickleError> {
        let mut budget = MAX_KEY_BYTES;
        let key = k.key(&mut budget).map_err(|e| match e {
            KeyError::Unhashable(t) => self.bad(at, op, format!("a {t} cannot be a dict key")),
            KeyError::TooLarge => self.limit(
                at,
                op,
                format!("a dict key (a {})", k.type_name()),
                "MAX_KEY_BYTES",
                MAX_KEY_BYTES,
                "the recorded files' keys are short names",
            ),
        })?;
        let mut m = d.map.borrow_mut();
        let DictMap { entries, index } = &mut *m;
        match index.entry(key) {
            std::collections::hash_map::Entry::Occupied(e) => entries[*e.get()].1 = v,
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(entries.len());
                entries.push((k, v));
            }
        }
        Ok(())
    }
    pub(super) fn memo_put(
        &mut self,
        at: usize,
        op: u8,
        id: u64,
        obj: Obj,
    ) -> Result<(), PickleError> {
        self.memo
            .put(id, obj)
            .map_err(|(what, limit, max, why)| PickleError::Limit {
                pos: at,
                opcode: opname(op),
                what,
                limit,
                max,
                why,
            })
    }
    pub(super) fn text_arg(&mut self, at: usize, op: u8) -> Result<String, PickleError> {
        let line = self.line(at, op)?;
        std::str::from_utf8(line)
            .map(str::to_string)
            .map_err(|_| self.bad(at, op, "argument is not ASCII text"))
    }
}
