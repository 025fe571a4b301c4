//! A safe reader for exactly the pickle subset that the paper's recorded dataset uses
//! (docs/original-code.md §1.2 "Serialisation"): Python 2 `cPickle` protocol 0, and protocols 1–4
//! for files a user re-saved. It rebuilds numpy arrays and scalars of bool/int/uint/float dtypes
//! through a whitelist of numpy's reconstruction hooks and plain lists, tuples, dicts, strings,
//! ints, floats, bools and None.
//!
//! Nothing a pickle names is ever imported or called: a GLOBAL is only compared against the
//! whitelist below, and REDUCE/BUILD are interpreted by this module for those few callables.
//! Anything else (another global, REDUCE of a non-whitelisted callable, BUILD on a plain object,
//! INST/OBJ/NEWOBJ, persistent ids, extension codes, protocol 5 buffers) is refused with an
//! error that names the opcode or the global and its byte offset.
//!
//! Whitelisted globals (module, name):
//! - `numpy.core.multiarray` / `numpy._core.multiarray` `_reconstruct` and `scalar`
//!   (Python 2 numpy writes the former, numpy ≥ 2 under Python 3 the latter);
//! - `numpy` `ndarray` and `dtype`;
//! - `_codecs` `encode` (Python 3 writes `bytes` as `_codecs.encode(str, 'latin1')` in protocols
//!   0–2), and `__builtin__`/`builtins` `bytes` (the empty `bytes` of Python 3, protocols 0–2).
//!
//! Hostile input: every resource the reader spends is bounded by the input's length and by the
//! `MAX_*` limits below, each checked *before* it allocates, so that any byte string is refused
//! (with its byte offset, the opcode and the limit) in time and memory linear in its length;
//! nothing recurses deeper than [`MAX_NESTING`] (neither building, converting nor dropping):
//! - memo ids must be dense ([`MAX_MEMO_SKIPPED_IDS`], [`MAX_MEMO_ENTRIES`]); a GET of an id
//!   never stored is refused;
//! - containers nest at most [`MAX_NESTING`] deep, measured while parsing; a list or dict can
//!   only be changed before it is placed inside another object (what every pickler writes), so
//!   the measured depths are exact and reference cycles cannot be built except a container
//!   holding itself, which the conversion refuses;
//! - the stack and MARK frames hold at most [`MAX_STACK_OBJECTS`] objects;
//! - dicts are hashed (insertion order kept), keys are at most [`MAX_KEY_BYTES`];
//! - a declared length (strings, bytes, long ints) is checked against the rest of the input and
//!   [`MAX_OBJECT_BYTES`]; an array's shape against its data and [`MAX_ARRAY_ELEMENTS`], with
//!   checked products;
//! - shared references cannot multiply the result beyond about twice the input's length.

mod limits;
mod machine;
mod numpy;
mod obj;
mod text;
mod value;
mod vm;

pub use limits::{
    PickleError, MAX_ARRAY_DIMS, MAX_ARRAY_ELEMENTS, MAX_KEY_BYTES, MAX_MEMO_ENTRIES,
    MAX_MEMO_SKIPPED_IDS, MAX_NESTING, MAX_OBJECT_BYTES, MAX_STACK_OBJECTS,
};
pub use value::{DType, Kind, NdArray, NdScalar, ScalarValue, Value};

use machine::Machine;
use obj::{to_value, Memo};

/// Read one pickle from `data`; the whole input must be that one pickle.
pub fn from_slice(data: &[u8]) -> Result<Value, PickleError> {
    let mut m = Machine {
        data,
        pos: 0,
        stack: Vec::new(),
        metastack: Vec::new(),
        meta_items: 0,
        memo: Memo::default(),
    };
    let top = m.run()?;
    // The memo holds a second copy of every scalar: free it before building the result.
    m.memo = Memo::default();
    if m.pos != data.len() {
        return Err(PickleError::Malformed {
            pos: m.pos,
            opcode: "STOP".into(),
            msg: format!(
                "{} bytes follow the end of the pickle (more than one pickle in the file?)",
                data.len() - m.pos
            ),
        });
    }
    // Each output node needs at least one input byte unless it is shared through the memo;
    // the budget stops a pickle that multiplies shared references from exhausting memory.
    let mut budget = data.len().saturating_mul(2).saturating_add(1024);
    to_value(&top, 0, &mut budget).map_err(|msg| PickleError::Malformed {
        pos: data.len(),
        opcode: "STOP".into(),
        msg,
    })
}

#[cfg(test)]
mod tests;
