//! The reader's limits on what a pickle may make it spend, and its errors.

/// Highest memo id plus one (protocol 0 `PUT`, `BINPUT`, `LONG_BINPUT`, `MEMOIZE`). Why this
/// value: a recorded file memoises one numpy scalar per taxel, 1670 images × 3948 taxels ≈ 6.6
/// million ids for the largest file (plus a few per frame); 2^25 ≈ 33.5 million leaves five
/// times that, and the memo's table stays under 1.4 GB even when a pickle uses every id.
/// Raise it (here) only for files with more memoised objects.
pub const MAX_MEMO_ENTRIES: usize = 1 << 25;

/// Memo ids one pickle may leave unused in total. Picklers number the memo densely (CPython:
/// `len(memo)`, cPickle from 1, pure-Python `pickle` skips one id for its keep-alive list), so
/// a new id is the next one or a few above; a hostile pickle that writes ids 4096, 8192, … would
/// otherwise make the memo table grow by thousands of slots per 5-byte opcode.
pub const MAX_MEMO_SKIPPED_IDS: u64 = 256;

/// Deepest nesting of lists, tuples and dicts (a container of scalars is depth 1). The recorded
/// files nest 3 deep (dict → list of images → list of scalars), an array's state tuple 2; CPython
/// itself cannot pickle beyond its recursion limit (1000). 200 keeps every recursive walk here
/// (conversion, key hashing, dropping) far inside the smallest thread stack (2 MiB).
pub const MAX_NESTING: usize = 200;

/// Objects on the unpickler's stack and MARK frames together. Picklers keep it small (protocol 0
/// appends item by item, protocols 1+ in batches of 1000); the bound keeps a run of 1-byte `DUP`
/// or `MARK` opcodes from costing 40 bytes of memory per input byte. A single tuple of more
/// than a million items is refused.
pub const MAX_STACK_OBJECTS: usize = 1 << 20;

/// Largest dict key, in bytes of text plus one per atom. The recorded files' keys are names of at
/// most 23 characters; the bound keeps hashing a key cheap whatever the pickle shares.
pub const MAX_KEY_BYTES: usize = 256;

/// Largest declared length of one string, bytes object or long integer. The largest object of a
/// recorded file is an array's raw data (3948 × 8 bytes); a file re-saved with all of a
/// participant's images as one float64 array would hold 1670 × 3948 × 8 ≈ 53 MB. 1 GiB leaves
/// twenty times that.
pub const MAX_OBJECT_BYTES: usize = 1 << 30;

/// Most elements of one numpy array (the product of its shape, checked): 2^28, a 2 GiB float64
/// array, forty times the largest array a re-saved recorded file could hold.
pub const MAX_ARRAY_ELEMENTS: usize = 1 << 28;

/// Most dimensions of one numpy array (numpy's own limit was 32 until numpy 2).
pub const MAX_ARRAY_DIMS: usize = 32;

/// Errors of the pickle reader; every variant carries the byte offset of the opcode.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PickleError {
    #[error("byte {pos}: the data ends inside {what} (truncated file?)")]
    Truncated { pos: usize, what: String },
    #[error("byte {pos}: opcode {opcode} is refused: {why}")]
    Refused {
        pos: usize,
        opcode: String,
        why: String,
    },
    #[error("byte {pos}: global `{module}.{name}` is refused (only numpy's array/scalar/dtype reconstruction hooks and `_codecs.encode` are allowed)")]
    Global {
        pos: usize,
        module: String,
        name: String,
    },
    #[error("byte {pos}: opcode {opcode}: {msg}")]
    Malformed {
        pos: usize,
        opcode: String,
        msg: String,
    },
    /// A documented limit (`limit` names the `pub const` of this module) was exceeded.
    #[error("byte {pos}: opcode {opcode}: {what} exceeds the limit {limit} = {max} ({why})")]
    Limit {
        pos: usize,
        opcode: String,
        what: String,
        limit: &'static str,
        max: u64,
        why: String,
    },
}
