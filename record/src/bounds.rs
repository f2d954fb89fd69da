//! MCAP records checked before the MCAP library parses them, and chunks decompressed within
//! a limit. The library's parser reserves what a string's length prefix claims before it
//! reads the string (one flipped bit in a recording's metadata asked for 1.9 GB: found by
//! `scripts/fuzz.sh mcap_reader`), slices an attachment's body before checking its length,
//! and decompresses a chunk into the size its header claims. Here every length prefix of a
//! record must fit in the record's own body, and a chunk in [`MAX_CHUNK`]; what does not is
//! damage, reported as such, and costs no allocation.

use mcap::records::op;

/// The largest chunk the reader decompresses (bytes). The recorder closes its chunks at
/// 256 KiB; other writers' defaults are a few MiB.
pub const MAX_CHUNK: u64 = 64 << 20;

/// A cursor over a record's body that only moves within it.
struct Body<'a> {
    b: &'a [u8],
}

impl<'a> Body<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.b.len() as u64 {
            return Err(format!(
                "{what} claims {n} bytes, {} are left in the record",
                self.b.len()
            ));
        }
        let (head, rest) = self.b.split_at(n as usize);
        self.b = rest;
        Ok(head)
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }

    /// A string or byte array with a u32 length prefix.
    fn string(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        self.skip(n as u64, what)
    }

    /// A map of strings to strings: a u32 byte length, then pairs, each string within it.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        let mut map = Body {
            b: self.take(n as u64, what)?,
        };
        while !map.b.is_empty() {
            map.string(what)?;
            map.string(what)?;
        }
        Ok(())
    }

    /// A map or array of fixed-size entries with a u32 byte length.
    fn fixed_map(&mut self, what: &str) -> Result<(), String> {
        let n = self.u32(what)?;
        self.skip(n as u64, what)
    }
}

/// Whether the length prefixes of a record (opcode `op`, body `body`) fit in its body, field
/// by field as the MCAP specification lays the record out.
pub fn check(op: u8, body: &[u8]) -> Result<(), String> {
    fields(op, &mut Body { b: body }).map_err(|e| format!("record {op:#04x}: {e}"))
}

fn fields(op: u8, b: &mut Body) -> Result<(), String> {
    match op {
        op::HEADER => {
            b.string("the profile")?;
            b.string("the library")
        }
        op::FOOTER => b.skip(20, "the footer"),
        op::SCHEMA => {
            b.skip(2, "the schema id")?;
            b.string("the schema name")?;
            b.string("the schema encoding")?;
            b.string("the schema data")
        }
        op::CHANNEL => {
            b.skip(4, "the channel ids")?;
            b.string("the topic")?;
            b.string("the message encoding")?;
            b.string_map("the channel metadata")
        }
        op::MESSAGE => b.skip(22, "the message header"),
        op::CHUNK => {
            b.skip(28, "the chunk header")?;
            b.string("the chunk compression")?;
            let n = b.u64("the chunk size")?;
            b.skip(n, "the chunk's records")
        }
        op::MESSAGE_INDEX => {
            b.skip(2, "the channel id")?;
            b.fixed_map("the message index")
        }
        op::CHUNK_INDEX => {
            b.skip(32, "the chunk index")?;
            b.fixed_map("the message index offsets")?;
            b.skip(8, "the message index length")?;
            b.string("the compression")?;
            b.skip(16, "the chunk sizes")
        }
        op::ATTACHMENT => {
            b.skip(16, "the attachment times")?;
            b.string("the attachment name")?;
            b.string("the media type")?;
            let n = b.u64("the attachment size")?;
            b.skip(n, "the attachment")?;
            b.skip(4, "the attachment CRC")
        }
        op::ATTACHMENT_INDEX => {
            b.skip(40, "the attachment index")?;
            b.string("the attachment name")?;
            b.string("the media type")
        }
        op::STATISTICS => {
            b.skip(42, "the statistics")?;
            b.fixed_map("the channel message counts")
        }
        op::METADATA => {
            b.string("the metadata name")?;
            b.string_map("the metadata")
        }
        op::METADATA_INDEX => {
            b.skip(16, "the metadata index")?;
            b.string("the metadata name")
        }
        op::SUMMARY_OFFSET => b.skip(17, "the summary offset"),
        op::DATA_END => b.skip(4, "the data end"),
        _ => Ok(()), // unknown records are skipped, never parsed
    }
}

/// The records of a chunk, decompressed (zstd, lz4 or none) into at most [`MAX_CHUNK`]
/// bytes, and what is wrong with them: a stream that breaks off keeps what it decoded before
/// the damage (those records are read, the chunk still counts as damaged), a size or CRC
/// that does not match the header is damage too.
pub fn decompress(header: &mcap::records::ChunkHeader, data: &[u8]) -> (Vec<u8>, Option<String>) {
    use std::io::Read;
    let size = header.uncompressed_size;
    if size > MAX_CHUNK {
        let e = format!(
            "the chunk claims {size} bytes uncompressed, more than the reader's limit of {MAX_CHUNK}"
        );
        return (Vec::new(), Some(e));
    }
    let mut out = Vec::with_capacity(size as usize);
    // One byte more than claimed: a stream that holds more is caught below.
    let broke = match header.compression.as_str() {
        "" => {
            out.extend_from_slice(&data[..data.len().min(size as usize + 1)]);
            None
        }
        "zstd" => zstd::stream::read::Decoder::with_buffer(data)
            .and_then(|d| d.take(size + 1).read_to_end(&mut out))
            .err()
            .map(|e| format!("zstd: {e}")),
        "lz4" => lz4::Decoder::new(data)
            .and_then(|d| d.take(size + 1).read_to_end(&mut out))
            .err()
            .map(|e| format!("lz4: {e}")),
        other => Some(format!("unsupported chunk compression \"{other}\"")),
    };
    let wrong = if let Some(e) = broke {
        Some(format!("{e} (after {} of {size} bytes)", out.len()))
    } else if out.len() as u64 != size {
        Some(format!(
            "the chunk holds {}{} bytes uncompressed, its header says {size}",
            if out.len() as u64 > size {
                "more than "
            } else {
                ""
            },
            out.len().min(size as usize)
        ))
    } else if header.uncompressed_crc != 0 && crc32fast::hash(&out) != header.uncompressed_crc {
        Some("the chunk's CRC does not match its records".into())
    } else {
        None
    };
    out.truncate(size as usize);
    (out, wrong)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn string(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn a_metadata_record_whose_lengths_fit_passes_and_the_fuzzers_one_is_refused() {
        let mut pair = string(b"robot");
        pair.extend(string(b"[geometry]"));
        let mut good = string(b"quartet");
        good.extend((pair.len() as u32).to_le_bytes());
        good.extend(&pair);
        assert_eq!(check(op::METADATA, &good), Ok(()));
        mcap::parse_record(op::METADATA, &good).unwrap();
        // A value's length prefix of 1.9 GB inside a 40-byte record.
        let mut bad = good.clone();
        let at = bad.len() - b"[geometry]".len() - 4;
        bad[at..at + 4].copy_from_slice(&1_919_252_047u32.to_le_bytes());
        let e = check(op::METADATA, &bad).unwrap_err();
        assert_eq!(
            e,
            "record 0x0c: the metadata claims 1919252047 bytes, 10 are left in the record"
        );
        // A map longer than the record.
        let mut long = good.clone();
        let at = 4 + 7;
        long[at..at + 4].copy_from_slice(&1000u32.to_le_bytes());
        assert!(check(op::METADATA, &long)
            .unwrap_err()
            .contains("the metadata claims 1000"));
    }

    #[test]
    fn an_attachment_shorter_than_its_header_is_refused_before_the_library_slices_it() {
        // Times, two empty strings, a data length of 0 and no CRC: 4 bytes short.
        let mut body = vec![0u8; 16];
        body.extend(string(b""));
        body.extend(string(b""));
        body.extend(0u64.to_le_bytes());
        assert!(check(op::ATTACHMENT, &body)
            .unwrap_err()
            .contains("the attachment CRC"));
        body.extend(0u32.to_le_bytes());
        assert_eq!(check(op::ATTACHMENT, &body), Ok(()));
        assert_eq!(
            check(op::ATTACHMENT, &[]).unwrap_err(),
            "record 0x09: the attachment times claims 16 bytes, 0 are left in the record"
        );
    }

    #[test]
    fn a_chunk_is_decompressed_within_the_limit_and_its_claims_checked() {
        let records = b"some records".to_vec();
        let header = |compression: &str, size: u64, crc: u32| mcap::records::ChunkHeader {
            message_start_time: 0,
            message_end_time: 0,
            uncompressed_size: size,
            uncompressed_crc: crc,
            compression: compression.into(),
            compressed_size: 0,
        };
        let z = zstd::bulk::compress(&records, 3).unwrap();
        let crc = crc32fast::hash(&records);
        let ok = |h, d: &[u8]| {
            let (out, e) = decompress(&h, d);
            assert_eq!(e, None);
            out
        };
        let bad = |h, d: &[u8]| decompress(&h, d).1.unwrap();
        assert_eq!(ok(header("zstd", 12, crc), &z), records);
        assert_eq!(ok(header("", 12, 0), &records), records);
        assert!(bad(header("zstd", 12, crc ^ 1), &z).contains("CRC"));
        assert_eq!(
            bad(header("zstd", 11, 0), &z),
            "the chunk holds more than 11 bytes uncompressed, its header says 11"
        );
        assert_eq!(
            bad(header("zstd", 13, 0), &z),
            "the chunk holds 12 bytes uncompressed, its header says 13"
        );
        assert!(bad(header("zstd", 1 << 40, 0), &z).contains("more than the reader's limit"));
        assert!(bad(header("bz2", 12, 0), &z).contains("unsupported"));
        let mut enc = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
        std::io::Write::write_all(&mut enc, &records).unwrap();
        let (l, r) = enc.finish();
        r.unwrap();
        assert_eq!(ok(header("lz4", 12, crc), &l), records);
        // A stream cut in the middle keeps what it decoded before the cut.
        let long: Vec<u8> = (0..200_000u32).flat_map(|i| i.to_le_bytes()).collect();
        let z = zstd::bulk::compress(&long, 3).unwrap();
        let (part, e) = decompress(&header("zstd", long.len() as u64, 0), &z[..z.len() / 2]);
        assert!(e.unwrap().starts_with("zstd: "));
        assert!(
            !part.is_empty() && long.starts_with(&part),
            "{} bytes kept",
            part.len()
        );
    }
}
