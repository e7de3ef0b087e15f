//! A small, strict reader of PGM (netpbm greymap) images, the format of the
//! built-in maps and of ROS map_server maps, so that loading a map needs no image
//! library.
//!
//! Read: `P5` (binary) and `P2` (ASCII, "plain") greymaps with `maxval` in
//! `1..=65535` (two big-endian bytes per sample when `maxval > 255`, as netpbm
//! says). The header is the magic, then width, height and maxval as decimal
//! numbers separated by whitespace, with `#` comments (to the end of the line)
//! anywhere before the maxval; exactly one whitespace byte follows the maxval.
//! Refused, each with a [`PgmError`] saying what is wrong (never a panic): any
//! other magic, a truncated header or raster, a number that is not a plain
//! decimal or is out of range (width or height 0, maxval 0 or > 65535), a sample
//! above the maxval, a comment in the raster, and anything but whitespace after
//! the raster (a PGM file holds one image here).

use thiserror::Error;

/// What is wrong with a PGM file. The map loader wraps it with the file's name
/// ([`super::MapError::Image`]).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum PgmError {
    #[error(
        "not a PGM image: it starts with {found}, a PGM starts with `P5` (binary) or `P2` (ASCII)"
    )]
    BadMagic { found: String },
    #[error("the header ends before its {field}")]
    TruncatedHeader { field: &'static str },
    #[error("header field {field}: found {found}, allowed {allowed}")]
    BadNumber {
        field: &'static str,
        found: String,
        allowed: &'static str,
    },
    #[error(
        "the byte after the maxval is {found}, not the single whitespace byte that ends the header"
    )]
    NoSeparator { found: String },
    #[error("the raster ends after {found} of the {expected} samples ({width}×{height})")]
    TruncatedData {
        width: u32,
        height: u32,
        expected: u64,
        found: u64,
    },
    #[error("the sample at row {row}, column {column}: found {found}, allowed an integer in 0..={maxval}")]
    BadSample {
        row: u32,
        column: u32,
        found: String,
        maxval: u16,
    },
    #[error("{bytes} bytes other than whitespace follow the raster (a PGM map holds one image)")]
    TrailingData { bytes: usize },
}

/// The sample encoding: `P5` or `P2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PgmEncoding {
    /// `P5`: one byte per sample (two, big-endian, when maxval > 255).
    Binary,
    /// `P2`: decimal numbers separated by whitespace.
    Ascii,
}

/// A parsed PGM header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PgmHeader {
    encoding: PgmEncoding,
    width: u32,
    height: u32,
    maxval: u16,
    /// Offset of the raster's first byte.
    raster: usize,
}

/// A decoded PGM: its samples row by row, the top row first, each in `0..=maxval`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Pgm {
    header: PgmHeader,
    samples: Vec<u16>,
}

/// PGM's whitespace (netpbm: blank, TAB, CR, LF, VT, FF).
fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\r' | b'\n' | b'\x0b' | b'\x0c')
}

/// A header number or sample as a message shows it: a decimal number as it reads
/// (at most 16 digits), anything else by its length only. The file's content is
/// never quoted: the path may name any file (#26).
fn show(bytes: &[u8]) -> String {
    if !bytes.is_empty() && bytes.len() <= 16 && bytes.iter().all(u8::is_ascii_digit) {
        format!("\"{}\"", bytes.escape_ascii())
    } else {
        format!(
            "{} byte{} that are not a decimal number (not shown)",
            bytes.len(),
            if bytes.len() == 1 { "" } else { "s" }
        )
    }
}

impl PgmHeader {
    /// Parses the header of `bytes` (the raster is not read: a map's size can be
    /// checked before anything is decoded).
    pub fn parse(bytes: &[u8]) -> Result<PgmHeader, PgmError> {
        let encoding = match bytes.get(..2) {
            Some(b"P5") => PgmEncoding::Binary,
            Some(b"P2") => PgmEncoding::Ascii,
            _ => {
                let found = if bytes.is_empty() {
                    "nothing (the file is empty)".to_string()
                } else {
                    "other bytes (not shown)".to_string()
                };
                return Err(PgmError::BadMagic { found });
            }
        };
        let mut pos = 2;
        // The magic must be followed by whitespace or a comment.
        match bytes.get(pos) {
            Some(&b) if is_space(b) || b == b'#' => {}
            Some(_) => {
                return Err(PgmError::BadMagic {
                    found: format!(
                        "`{}` and then a byte that is not whitespace (not shown)",
                        String::from_utf8_lossy(&bytes[..2])
                    ),
                })
            }
            None => return Err(PgmError::TruncatedHeader { field: "width" }),
        }
        let mut number = |field: &'static str, max: u32, allowed: &'static str| {
            // Whitespace and comments before the number.
            loop {
                match bytes.get(pos) {
                    None => return Err(PgmError::TruncatedHeader { field }),
                    Some(&b) if is_space(b) => pos += 1,
                    Some(b'#') => {
                        while let Some(&b) = bytes.get(pos) {
                            if b == b'\n' || b == b'\r' {
                                break;
                            }
                            pos += 1;
                        }
                    }
                    Some(_) => break,
                }
            }
            let start = pos;
            while bytes.get(pos).is_some_and(|&b| !is_space(b) && b != b'#') {
                pos += 1;
            }
            let token = &bytes[start..pos];
            let bad = || PgmError::BadNumber {
                field,
                found: show(token),
                allowed,
            };
            if !token.iter().all(u8::is_ascii_digit) {
                return Err(bad());
            }
            let mut v: u32 = 0;
            for &d in token {
                v = v
                    .checked_mul(10)
                    .and_then(|v| v.checked_add(u32::from(d - b'0')))
                    .filter(|&v| v <= max)
                    .ok_or_else(bad)?;
            }
            if v == 0 {
                return Err(bad());
            }
            Ok(v)
        };
        let width = number("width", u32::MAX, "an integer >= 1")?;
        let height = number("height", u32::MAX, "an integer >= 1")?;
        let maxval = number("maxval", 65535, "an integer in 1..=65535")? as u16;
        match bytes.get(pos) {
            Some(&b) if is_space(b) => pos += 1,
            Some(_) => {
                return Err(PgmError::NoSeparator {
                    found: format!("another byte (not shown), at offset {pos}"),
                })
            }
            None => {}
        }
        Ok(PgmHeader {
            encoding,
            width,
            height,
            maxval,
            raster: pos,
        })
    }

    pub fn encoding(&self) -> PgmEncoding {
        self.encoding
    }

    pub fn width(&self) -> u32 {
        self.width
    }

    pub fn height(&self) -> u32 {
        self.height
    }

    pub fn maxval(&self) -> u16 {
        self.maxval
    }

    /// Decodes the raster of `bytes`, the file this header was parsed from.
    pub fn decode(&self, bytes: &[u8]) -> Result<Pgm, PgmError> {
        let n = u64::from(self.width) * u64::from(self.height);
        let raster = bytes.get(self.raster..).unwrap_or_default();
        let (w, h, maxval) = (self.width, self.height, self.maxval);
        let truncated = |found: u64| PgmError::TruncatedData {
            width: w,
            height: h,
            expected: n,
            found,
        };
        let at = |i: usize| {
            (
                (i as u64 / u64::from(w)) as u32,
                (i as u64 % u64::from(w)) as u32,
            )
        };
        let mut samples = Vec::new();
        let rest = match self.encoding {
            PgmEncoding::Binary => {
                let per = if maxval > 255 { 2 } else { 1 };
                let have = raster.len() as u64 / per;
                if have < n {
                    return Err(truncated(have));
                }
                let len = (n * per) as usize;
                samples.reserve_exact(n as usize);
                if per == 1 {
                    samples.extend(raster[..len].iter().map(|&b| u16::from(b)));
                } else {
                    samples.extend(
                        raster[..len]
                            .chunks_exact(2)
                            .map(|c| u16::from_be_bytes([c[0], c[1]])),
                    );
                }
                if let Some(i) = samples.iter().position(|&v| v > maxval) {
                    let (row, column) = at(i);
                    return Err(PgmError::BadSample {
                        row,
                        column,
                        found: samples[i].to_string(),
                        maxval,
                    });
                }
                &raster[len..]
            }
            PgmEncoding::Ascii => {
                // At most one sample per two bytes: a huge header over a short file
                // reserves no more than the file could hold.
                samples.reserve_exact((n as usize).min(raster.len() / 2 + 1));
                let mut pos = 0;
                while (samples.len() as u64) < n {
                    while raster.get(pos).is_some_and(|&b| is_space(b)) {
                        pos += 1;
                    }
                    if pos == raster.len() {
                        return Err(truncated(samples.len() as u64));
                    }
                    let start = pos;
                    while raster.get(pos).is_some_and(|&b| !is_space(b)) {
                        pos += 1;
                    }
                    let token = &raster[start..pos];
                    let value = token
                        .iter()
                        .all(u8::is_ascii_digit)
                        .then(|| {
                            token.iter().try_fold(0u16, |v, &d| {
                                v.checked_mul(10)?.checked_add(u16::from(d - b'0'))
                            })
                        })
                        .flatten()
                        .filter(|&v| v <= maxval);
                    match value {
                        Some(v) => samples.push(v),
                        None => {
                            let (row, column) = at(samples.len());
                            return Err(PgmError::BadSample {
                                row,
                                column,
                                found: show(token),
                                maxval,
                            });
                        }
                    }
                }
                &raster[pos..]
            }
        };
        let trailing = rest.iter().filter(|&&b| !is_space(b)).count();
        if trailing > 0 {
            return Err(PgmError::TrailingData { bytes: trailing });
        }
        Ok(Pgm {
            header: *self,
            samples,
        })
    }
}

impl Pgm {
    /// Parses and decodes a whole PGM file.
    pub fn decode(bytes: &[u8]) -> Result<Pgm, PgmError> {
        PgmHeader::parse(bytes)?.decode(bytes)
    }

    pub fn header(&self) -> &PgmHeader {
        &self.header
    }

    /// The samples as read, row by row from the top, each in `0..=maxval`.
    pub fn samples(&self) -> &[u16] {
        &self.samples
    }

    /// The samples on the 16-bit scale (`0..=65535`), row by row from the top.
    ///
    /// Scaled exactly as the `image` crate (0.25) decodes a PGM and widens it to
    /// 16 bits, so that a map reads the same cells as when emrl decoded it with
    /// that crate: a maxval below 255 is first scaled to 8 bits (`v · (255 /
    /// maxval)` in `f32`, rounded), an 8-bit value `v` becomes `257 v`, and a
    /// maxval in 256..65535 is scaled to 16 bits (`v · (65535 / maxval)` in `f32`,
    /// rounded).
    pub fn to_u16_scale(&self) -> Vec<u16> {
        let m = self.header.maxval;
        if m <= 255 {
            let factor = 255.0_f32 / f32::from(m);
            self.samples
                .iter()
                .map(|&v| {
                    let v8 = if m == 255 {
                        v
                    } else {
                        (f32::from(v) * factor).round() as u16
                    };
                    v8 * 257
                })
                .collect()
        } else if m == u16::MAX {
            self.samples.clone()
        } else {
            let factor = 65535.0_f32 / f32::from(m);
            self.samples
                .iter()
                .map(|&v| (f32::from(v) * factor).round() as u16)
                .collect()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(bytes: &[u8]) -> PgmError {
        Pgm::decode(bytes).unwrap_err()
    }

    #[test]
    fn reads_binary_and_ascii_with_comments() {
        let p = Pgm::decode(b"P5\n# made by hand\n3 # width\n2\n255\n\x00\x01\x02\xfd\xfe\xff")
            .unwrap();
        assert_eq!((p.header().width(), p.header().height()), (3, 2));
        assert_eq!(p.header().encoding(), PgmEncoding::Binary);
        assert_eq!(p.samples(), &[0, 1, 2, 253, 254, 255]);
        assert_eq!(
            p.to_u16_scale(),
            vec![0, 257, 514, 253 * 257, 254 * 257, 65535]
        );

        let p = Pgm::decode(b"P2 3 2 15\n0 1 2\n 13\t14\r\n15\n\n").unwrap();
        assert_eq!(p.header().encoding(), PgmEncoding::Ascii);
        assert_eq!(p.samples(), &[0, 1, 2, 13, 14, 15]);
        assert_eq!(p.to_u16_scale()[5], 65535);
        assert_eq!(p.to_u16_scale()[1], 17 * 257);

        // 16 bits: two big-endian bytes per sample.
        let p = Pgm::decode(b"P5 2 1 65535\n\x01\x02\xff\xff").unwrap();
        assert_eq!(p.samples(), &[0x0102, 0xffff]);
        let p = Pgm::decode(b"P2 2 1 1000\n0 1000").unwrap();
        assert_eq!(p.to_u16_scale(), vec![0, 65535]);
        // Binary data may contain whitespace-like bytes; one separator after maxval.
        let p = Pgm::decode(b"P5 2 1 255\n\n ").unwrap();
        assert_eq!(p.samples(), &[10, 32]);
    }

    #[test]
    fn bad_magic() {
        assert!(matches!(err(b""), PgmError::BadMagic { found } if found.contains("empty")));
        // The bytes found are not quoted (#26: the path may name any file).
        assert!(
            matches!(err(b"P6\n1 1\n255\n\0\0\0"), PgmError::BadMagic { found } if found == "other bytes (not shown)")
        );
        assert!(
            matches!(err(b"P5x 1 1 255\n\0"), PgmError::BadMagic { found } if !found.contains('x'))
        );
        assert!(matches!(err(b"P"), PgmError::BadMagic { .. }));
        assert!(matches!(err(b"P55 1 1 255\n\0"), PgmError::BadMagic { .. }));
        assert!(matches!(err(b"\x89PNG\r\n"), PgmError::BadMagic { .. }));
    }

    #[test]
    fn truncated_header_and_data() {
        assert_eq!(err(b"P5"), PgmError::TruncatedHeader { field: "width" });
        assert_eq!(
            err(b"P5\n12"),
            PgmError::TruncatedHeader { field: "height" }
        );
        assert_eq!(
            err(b"P5\n1 2 # no maxval\n"),
            PgmError::TruncatedHeader { field: "maxval" }
        );
        let e = err(b"P5\n4 4\n255\n\x00\x00");
        assert_eq!(
            e,
            PgmError::TruncatedData {
                width: 4,
                height: 4,
                expected: 16,
                found: 2
            }
        );
        assert!(e.to_string().contains("after 2 of the 16 samples"), "{e}");
        // No raster at all, and an odd byte of a 16-bit sample.
        assert!(matches!(
            err(b"P5 2 2 255"),
            PgmError::TruncatedData { found: 0, .. }
        ));
        assert!(matches!(
            err(b"P5 1 1 256\n\x00"),
            PgmError::TruncatedData { found: 0, .. }
        ));
        assert!(matches!(
            err(b"P2 2 2 255\n1 2 3\n"),
            PgmError::TruncatedData { found: 3, .. }
        ));
    }

    #[test]
    fn bad_numbers() {
        let field = |b: &[u8]| match err(b) {
            PgmError::BadNumber { field, .. } => field,
            e => panic!("{e}"),
        };
        assert_eq!(field(b"P5\n-1 2 255\n"), "width");
        assert_eq!(field(b"P5\n+1 2 255\n"), "width");
        assert_eq!(field(b"P5\n0 2 255\n"), "width");
        assert_eq!(field(b"P5\n1 0x2 255\n"), "height");
        assert_eq!(field(b"P5\n1 99999999999 255\n"), "height");
        assert_eq!(field(b"P5\n1 1 0\n"), "maxval");
        assert_eq!(field(b"P5\n1 1 65536\n"), "maxval");
        assert_eq!(field(b"P5\n1 1 2.5\n"), "maxval");
        assert_eq!(field(b"P5\n1 1 \xff\n"), "maxval");
        let e = err(b"P5\n1 1 70000\n\0");
        assert!(
            e.to_string()
                .contains("maxval: found \"70000\", allowed an integer in 1..=65535"),
            "{e}"
        );
        // The maxval ends with one whitespace byte, not a comment.
        assert!(matches!(
            err(b"P5 1 1 255#c\n\0"),
            PgmError::NoSeparator { .. }
        ));
    }

    #[test]
    fn bad_samples_and_trailing_data() {
        let e = err(b"P5 2 2 100\n\x00\x64\x65\x00");
        assert_eq!(
            e,
            PgmError::BadSample {
                row: 1,
                column: 0,
                found: "101".into(),
                maxval: 100
            }
        );
        assert!(
            matches!(err(b"P5 1 1 1000\n\x03\xe9"), PgmError::BadSample { found, .. } if found == "1001")
        );
        assert!(matches!(
            err(b"P2 2 1 255\n1 256"),
            PgmError::BadSample {
                row: 0,
                column: 1,
                ..
            }
        ));
        // a sample that is no number, negative, above maxval, or split by a comment
        for bad in [
            &b"P2 2 1 255\n1 x"[..],
            &b"P2 2 1 255\n1 -2"[..],
            &b"P2 2 1 65535\n1 99999"[..],
            &b"P2 2 1 255\n1 # c\n 2"[..],
        ] {
            assert!(
                matches!(err(bad), PgmError::BadSample { .. }),
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
        assert_eq!(
            err(b"P5 1 1 255\n\x00xyz\n"),
            PgmError::TrailingData { bytes: 3 }
        );
        assert_eq!(
            err(b"P2 1 1 255\n0 0\n"),
            PgmError::TrailingData { bytes: 1 }
        );
    }

    #[test]
    fn huge_headers_are_refused_without_allocating() {
        // 4e9 × 4e9 samples claimed over a few bytes: truncated, nothing reserved.
        assert!(matches!(
            err(b"P5 4000000000 4000000000 255\n\0\0"),
            PgmError::TruncatedData { .. }
        ));
        assert!(matches!(
            err(b"P2 4000000000 4000000000 255\n0 0"),
            PgmError::TruncatedData { found: 2, .. }
        ));
    }

    /// Every built-in map, and PGMs of every maxval, decode to the same 16-bit
    /// pixels as with the `image` crate (which decoded the maps before).
    #[test]
    fn same_pixels_as_the_image_crate() {
        fn with_image(bytes: &[u8]) -> Vec<u16> {
            let img = image::load_from_memory_with_format(bytes, image::ImageFormat::Pnm).unwrap();
            assert!(!img.color().has_alpha());
            img.to_rgba16()
                .pixels()
                .map(|p| {
                    assert!(p.0[0] == p.0[1] && p.0[1] == p.0[2] && p.0[3] == 65535);
                    p.0[0]
                })
                .collect()
        }
        for name in ["s1", "s2"] {
            let path = format!("{}/maps/{name}.pgm", env!("CARGO_MANIFEST_DIR"));
            let bytes = std::fs::read(&path).unwrap();
            let ours = Pgm::decode(&bytes).unwrap();
            assert_eq!(ours.header().maxval(), 255);
            assert_eq!(ours.to_u16_scale(), with_image(&bytes), "{path}");
        }
        let mut maxvals: Vec<u16> = (1..=300).collect();
        maxvals.extend([1000, 4095, 12345, 32768, 65534, 65535]);
        for m in maxvals {
            let values: Vec<u16> = (0..=m)
                .step_by(usize::from(m / 400 + 1))
                .chain([m])
                .collect();
            let mut p5 = format!("P5\n{} 1\n{m}\n", values.len()).into_bytes();
            let mut p2 = format!("P2\n{} 1\n{m}\n", values.len()).into_bytes();
            for &v in &values {
                if m > 255 {
                    p5.extend(v.to_be_bytes());
                } else {
                    p5.push(v as u8);
                }
                p2.extend(format!("{v} ").bytes());
            }
            for bytes in [p5, p2] {
                let ours = Pgm::decode(&bytes).unwrap();
                assert_eq!(ours.samples(), &values[..]);
                assert_eq!(ours.to_u16_scale(), with_image(&bytes), "maxval {m}");
            }
        }
    }
}
