//! The zip container of an `.npz` file, parsed without trusting it.
//!
//! This parser is hand-written on purpose, where the inflating is `flate2`'s: it is what
//! enforces the bounds before anything is allocated. The end records and the central directory
//! are read only within the file's size and [`MAX_CENTRAL_DIRECTORY`], the member count is
//! bounded by [`MAX_NPZ_MEMBERS`], every member's data must lie inside the file, and a member's
//! declared size is checked against [`MAX_ARRAY_BYTES`] and against what deflate can make of its
//! compressed bytes before a buffer of that size exists. A zip library reads a member into
//! whatever it declares (or streams it without a bound), and would leave these checks to be
//! redone around it.

use super::inflate;
use crate::data::{MAX_ARRAY_BYTES, MAX_NPY_HEADER_BYTES, MAX_NPZ_MEMBERS};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};

/// The central directory may not be larger than this (64 members with long names).
const MAX_CENTRAL_DIRECTORY: u64 = 1 << 22;
/// Deflate cannot inflate one byte to more than 1032 (a 258-byte match in 2 bits).
const DEFLATE_MAX_RATIO: u64 = 1032;
/// Compressed bytes read to decode a member's `.npy` header (which is at most
/// MAX_NPY_HEADER_BYTES; deflate needs less than 2 bytes per byte of it, plus block headers).
const PEEK_INPUT: u64 = 4 * MAX_NPY_HEADER_BYTES as u64;

/// One member, as the central directory (and its local header) describe it.
pub(super) struct Member {
    /// Name without the `.npy` suffix.
    pub array: String,
    method: u16,
    crc32: u32,
    compressed: u64,
    /// The size it declares, in bytes.
    pub uncompressed: u64,
    data_offset: u64,
}

/// An open `.npz` file and its members.
pub(super) struct Npz {
    file: File,
    pub members: Vec<Member>,
}

fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}
fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}
fn u64_at(b: &[u8], i: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[i..i + 8]);
    u64::from_le_bytes(a)
}

/// `len` bytes at `offset`; an error when the file is shorter.
fn read_at(file: &mut File, offset: u64, len: u64) -> Result<Vec<u8>, String> {
    file.seek(SeekFrom::Start(offset))
        .map_err(|e| format!("cannot seek: {e}"))?;
    // Every caller has bounded `len` by the file's size first.
    let mut out = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    (&mut *file)
        .take(len)
        .read_to_end(&mut out)
        .map_err(|e| format!("cannot read: {e}"))?;
    if (out.len() as u64) < len {
        return Err(format!(
            "the file ends {} bytes into a {len}-byte record at offset {offset} (truncated)",
            out.len()
        ));
    }
    Ok(out)
}

/// Where the central directory is: member count, size, offset, and where it must end by.
struct Directory {
    n: u64,
    size: u64,
    offset: u64,
    end_limit: u64,
}

/// Find the end-of-central-directory record (and the zip64 one it points to) of a file of
/// `size` bytes.
fn directory(file: &mut File, size: u64) -> Result<Directory, String> {
    const EOCD: usize = 22;
    if size < EOCD as u64 {
        return Err(format!(
            "{size} bytes is too short for a zip file (truncated?)"
        ));
    }
    let tail_len = size.min(EOCD as u64 + 65_535);
    let tail = read_at(file, size - tail_len, tail_len)?;
    let at = (0..=tail.len() - EOCD)
        .rev()
        .find(|&i| {
            u32_at(&tail, i) == 0x0605_4b50
                && i + EOCD + u16_at(&tail, i + 20) as usize == tail.len()
        })
        .ok_or("no zip end-of-central-directory record (truncated, or not a zip file)")?;
    let eocd_pos = size - tail_len + at as u64;
    let e = &tail[at..at + EOCD];
    if u16_at(e, 4) != 0 || u16_at(e, 6) != 0 {
        return Err("a multi-disk zip file is not supported".into());
    }
    let mut d = Directory {
        n: u16_at(e, 10) as u64,
        size: u32_at(e, 12) as u64,
        offset: u32_at(e, 16) as u64,
        end_limit: eocd_pos,
    };
    if d.n == 0xFFFF || d.size == 0xFFFF_FFFF || d.offset == 0xFFFF_FFFF {
        let loc_pos = eocd_pos
            .checked_sub(20)
            .ok_or("the zip64 locator is missing (truncated?)")?;
        let loc = read_at(file, loc_pos, 20)?;
        if u32_at(&loc, 0) != 0x0706_4b50 {
            return Err("the zip64 locator is missing".into());
        }
        let z_off = u64_at(&loc, 8);
        if z_off.checked_add(56).is_none_or(|end| end > loc_pos) {
            return Err("the zip64 end record lies outside the file".into());
        }
        let z = read_at(file, z_off, 56)?;
        if u32_at(&z, 0) != 0x0606_4b50 {
            return Err("the zip64 end record is missing".into());
        }
        d = Directory {
            n: u64_at(&z, 32),
            size: u64_at(&z, 40),
            offset: u64_at(&z, 48),
            end_limit: z_off,
        };
    }
    if d.n > MAX_NPZ_MEMBERS as u64 {
        return Err(format!(
            "{} members, more than the maximum of {MAX_NPZ_MEMBERS} (`MAX_NPZ_MEMBERS`)",
            d.n
        ));
    }
    if d.size > MAX_CENTRAL_DIRECTORY
        || d.offset
            .checked_add(d.size)
            .is_none_or(|end| end > d.end_limit)
    {
        return Err(format!(
            "the central directory ({} bytes at offset {}) does not fit in the file's {size} \
             bytes (truncated?)",
            d.size, d.offset
        ));
    }
    Ok(d)
}

/// A central directory entry at `cd[i..]`: its name, the fields of a [`Member`] (with
/// `data_offset` still the local header's offset), and where the next entry starts.
fn entry(cd: &[u8], i: usize) -> Result<(String, u16, Member, usize), String> {
    if i + 46 > cd.len() || u32_at(cd, i) != 0x0201_4b50 {
        return Err("a central directory entry is broken".into());
    }
    let flags = u16_at(cd, i + 8);
    let method = u16_at(cd, i + 10);
    let crc32 = u32_at(cd, i + 16);
    let mut compressed = u32_at(cd, i + 20) as u64;
    let mut uncompressed = u32_at(cd, i + 24) as u64;
    let name_len = u16_at(cd, i + 28) as usize;
    let extra_len = u16_at(cd, i + 30) as usize;
    let comment_len = u16_at(cd, i + 32) as usize;
    let mut local = u32_at(cd, i + 42) as u64;
    let end = i + 46 + name_len + extra_len + comment_len;
    if end > cd.len() {
        return Err("a central directory entry is broken".into());
    }
    let name = std::str::from_utf8(&cd[i + 46..i + 46 + name_len])
        .map_err(|_| "a member name is not UTF-8".to_string())?
        .to_string();
    // The zip64 extra field holds the sizes and offset that are 0xFFFFFFFF above.
    let mut x = &cd[i + 46 + name_len..i + 46 + name_len + extra_len];
    while x.len() >= 4 {
        let (id, len) = (u16_at(x, 0), u16_at(x, 2) as usize);
        let body = x.get(4..4 + len).ok_or("a zip extra field is broken")?;
        if id == 1 {
            let mut b = body;
            for field in [&mut uncompressed, &mut compressed, &mut local] {
                if *field == 0xFFFF_FFFF {
                    if b.len() < 8 {
                        return Err("a zip64 extra field is broken".into());
                    }
                    *field = u64_at(b, 0);
                    b = &b[8..];
                }
            }
        }
        x = &x[4 + len..];
    }
    let array = name.strip_suffix(".npy").unwrap_or(&name).to_string();
    let member = Member {
        array,
        method,
        crc32,
        compressed,
        uncompressed,
        data_offset: local,
    };
    Ok((name, flags, member, end))
}

impl Npz {
    /// Parse the central directory (and each member's local header).
    pub fn open(mut file: File) -> Result<Npz, String> {
        let size = file
            .metadata()
            .map_err(|e| format!("cannot stat: {e}"))?
            .len();
        let dir = directory(&mut file, size)?;
        let cd = read_at(&mut file, dir.offset, dir.size)?;
        let cd_off = dir.offset;
        let mut members: Vec<Member> = Vec::new();
        let mut i = 0usize;
        for _ in 0..dir.n {
            let (name, flags, mut m, next) = entry(&cd, i)?;
            i = next;
            let what = |msg: &str| format!("member `{name}`: {msg}");
            if flags & 1 != 0 {
                return Err(what("encrypted"));
            }
            if m.method != 0 && m.method != 8 {
                return Err(what(&format!(
                    "compression method {} is not supported (only stored and deflate)",
                    m.method
                )));
            }
            if members.iter().any(|o| o.array == m.array) {
                return Err(what("appears twice"));
            }
            let local = m.data_offset;
            if local.checked_add(30).is_none_or(|e| e > cd_off) {
                return Err(what("its local header lies outside the file"));
            }
            let lh = read_at(&mut file, local, 30)?;
            if u32_at(&lh, 0) != 0x0403_4b50 {
                return Err(what("its local header is missing"));
            }
            m.data_offset = local + 30 + u16_at(&lh, 26) as u64 + u16_at(&lh, 28) as u64;
            if m.data_offset
                .checked_add(m.compressed)
                .is_none_or(|e| e > cd_off)
            {
                return Err(what(&format!(
                    "its {} compressed bytes do not fit in the file's {size} bytes (truncated?)",
                    m.compressed
                )));
            }
            if m.method == 0 && m.compressed != m.uncompressed {
                return Err(what("stored, but its sizes differ"));
            }
            members.push(m);
        }
        Ok(Npz { file, members })
    }

    /// The index of the member of array `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.members.iter().position(|m| m.array == name)
    }

    /// Check the size that member `k` declares against what deflate can make of its compressed
    /// bytes and against `MAX_ARRAY_BYTES` (plus a `.npy` header): before anything is read.
    pub fn check_declared(&self, k: usize) -> Result<(), String> {
        let m = &self.members[k];
        let (e, c) = (m.uncompressed, m.compressed);
        if m.method == 8 && e > c.saturating_mul(DEFLATE_MAX_RATIO).saturating_add(1024) {
            return Err(format!(
                "its zip entry declares {e} bytes from {c} compressed bytes, more than \
                 deflate can produce (a zip bomb?)"
            ));
        }
        if e > MAX_ARRAY_BYTES + MAX_NPY_HEADER_BYTES as u64 {
            return Err(format!(
                "its zip entry declares {e} bytes, more than the maximum of \
                 {MAX_ARRAY_BYTES} bytes per array (`MAX_ARRAY_BYTES`)"
            ));
        }
        Ok(())
    }

    /// The first bytes of member `k`, at most `MAX_NPY_HEADER_BYTES` of them (its `.npy`
    /// header), decoded from at most `PEEK_INPUT` compressed bytes.
    pub fn head(&mut self, k: usize) -> Result<Vec<u8>, String> {
        let m = &self.members[k];
        let (e, c) = (m.uncompressed, m.compressed);
        let peek_len = e.min(MAX_NPY_HEADER_BYTES as u64);
        if m.method == 0 {
            return read_at(&mut self.file, m.data_offset, peek_len);
        }
        let input = self.compressed(k, PEEK_INPUT)?;
        let mut p = vec![0u8; peek_len as usize];
        let got = match inflate::inflate(input, &mut p, true) {
            Err(inflate::Error::Truncated) if c > PEEK_INPUT => {
                return Err(format!(
                    "the .npy header does not decode from the first {PEEK_INPUT} compressed bytes"
                ))
            }
            r => r.map_err(|e| e.describe(None))?,
        };
        p.truncate(got);
        Ok(p)
    }

    /// Member `k`'s compressed bytes, read through a limit of at most `limit` of them.
    fn compressed(&mut self, k: usize, limit: u64) -> Result<impl Read + '_, String> {
        let m = &self.members[k];
        self.file
            .seek(SeekFrom::Start(m.data_offset))
            .map_err(|e| format!("cannot seek: {e}"))?;
        Ok((&mut self.file).take(m.compressed.min(limit)))
    }

    /// The whole of member `k`: exactly the size it declares (checked by [`Npz::check_declared`]
    /// and by the caller against its `.npy` header), with its CRC-32 checked. A deflate stream
    /// that inflates to more, or to less, is refused.
    pub fn read_whole(&mut self, k: usize) -> Result<Vec<u8>, String> {
        let (e, c, crc, stored) = {
            let m = &self.members[k];
            (m.uncompressed, m.compressed, m.crc32, m.method == 0)
        };
        let e_len = usize::try_from(e).map_err(|_| format!("{e} bytes do not fit in memory"))?;
        let out = if stored {
            read_at(&mut self.file, self.members[k].data_offset, c)?
        } else {
            // A deflate stream of e bytes never needs more input than this (stored blocks
            // cost 5 bytes per 65,535); a longer one is read only that far.
            let cap = e.saturating_add(e / 64).saturating_add(65_536);
            let input = self.compressed(k, cap)?;
            let mut out = vec![0u8; e_len];
            match inflate::inflate(input, &mut out, false) {
                Ok(_) => {}
                Err(inflate::Error::Truncated) if c > cap => {
                    return Err(format!(
                        "its {c} compressed bytes are more than a deflate stream of the {e} \
                         bytes it declares needs: refused (a zip bomb?)"
                    ))
                }
                Err(err) => return Err(err.describe(Some(e))),
            }
            out
        };
        if inflate::crc32(&out) != crc {
            return Err("CRC-32 mismatch: the member is corrupt".into());
        }
        Ok(out)
    }
}
