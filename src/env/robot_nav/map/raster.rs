//! Map images: telling their format by their first bytes, decoding them (PGM by
//! emrl's own reader, the others by the `image` crate with the `png` feature) with
//! their size checked from the header first, and their pixels turned into blocked
//! and free cells by ROS map_server's rules.

use super::{MapError, MapMode, MAX_CELLS};

/// A decoded map image: RGBA on the 16-bit scale, row by row from the top.
pub(super) struct Pixels {
    pub(super) width: usize,
    pub(super) height: usize,
    has_alpha: bool,
    rgba16: Vec<[u16; 4]>,
}

/// The image formats a map may name, told by their first bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ImageKind {
    /// `P5` / `P2`: read by [`super::super::pgm`], always.
    Pgm,
    /// PNG, or a netpbm image other than a PGM (PBM, PPM, PAM): decoded by the
    /// `image` crate, with the `png` feature.
    Png,
    OtherPnm(&'static str),
}

fn image_kind(bytes: &[u8]) -> Option<ImageKind> {
    match bytes.get(..2)? {
        b"P2" | b"P5" => Some(ImageKind::Pgm),
        b"P1" | b"P4" => Some(ImageKind::OtherPnm("PBM")),
        b"P3" | b"P6" => Some(ImageKind::OtherPnm("PPM")),
        b"P7" => Some(ImageKind::OtherPnm("PAM")),
        _ if bytes.starts_with(b"\x89PNG\r\n\x1a\n") => Some(ImageKind::Png),
        _ => None,
    }
}

/// Decodes a map image, checking its size (against the YAML's `width` /
/// `height` and [`MAX_CELLS`]) from its header before decoding.
pub(super) fn decode_image(
    bytes: &[u8],
    said_width: Option<u64>,
    said_height: Option<u64>,
    image: &str,
    file: &str,
) -> Result<Pixels, MapError> {
    let img_err = |message: String| MapError::Image {
        file: file.to_string(),
        image: image.to_string(),
        message,
    };
    let check_size = |w: u32, h: u32| -> Result<(), MapError> {
        let (width, height) = (w as usize, h as usize);
        if width == 0 || height == 0 {
            return Err(img_err("the image is empty".into()));
        }
        for (field, said, actual) in [("width", said_width, w), ("height", said_height, h)] {
            match said {
                Some(said) if said != u64::from(actual) => {
                    return Err(MapError::SizeMismatch {
                        file: file.to_string(),
                        field: field.into(),
                        image: image.to_string(),
                        width,
                        height,
                        said,
                    });
                }
                _ => {}
            }
        }
        if u64::from(w) * u64::from(h) > MAX_CELLS {
            return Err(img_err(format!(
                "the image is {width}×{height} pixels; at most {MAX_CELLS} cells are supported"
            )));
        }
        Ok(())
    };
    match image_kind(bytes) {
        Some(ImageKind::Pgm) => {
            let header =
                super::super::pgm::PgmHeader::parse(bytes).map_err(|e| img_err(e.to_string()))?;
            check_size(header.width(), header.height())?;
            let pgm = header.decode(bytes).map_err(|e| img_err(e.to_string()))?;
            Ok(Pixels {
                width: header.width() as usize,
                height: header.height() as usize,
                has_alpha: false,
                rgba16: pgm
                    .to_u16_scale()
                    .into_iter()
                    .map(|v| [v, v, v, u16::MAX])
                    .collect(),
            })
        }
        #[cfg(feature = "png")]
        Some(ImageKind::Png | ImageKind::OtherPnm(_)) => {
            decode_with_image_crate(bytes, &check_size, &img_err)
        }
        #[cfg(not(feature = "png"))]
        Some(ImageKind::Png) => Err(img_err(
            "the image is a PNG; map format PNG needs emrl's `png` feature (this build is without it); PGM maps are always read".into(),
        )),
        #[cfg(not(feature = "png"))]
        Some(ImageKind::OtherPnm(kind)) => Err(img_err(format!(
            "the image is a {kind}; map format {kind} needs emrl's `png` feature (this build is without it); PGM maps are always read"
        ))),
        None => Err(img_err(unknown_format(bytes))),
    }
}

/// The message for data that is neither a PGM nor a PNG.
fn unknown_format(bytes: &[u8]) -> String {
    #[cfg(feature = "png")]
    if let Ok(format) = image::guess_format(bytes) {
        return format!("the data is {format:?}; only PGM/PNM and PNG are supported");
    }
    if bytes.is_empty() {
        return "the file is empty; a map image is a PGM (P5 / P2) or a PNG".into();
    }
    // The file's bytes are not quoted: the path may name any file (#26).
    format!(
        "by its first bytes ({} bytes in all) it is neither a PGM (P5 / P2) nor a PNG",
        bytes.len()
    )
}

/// Decodes a PNG (or a PBM / PPM / PAM) with the `image` crate.
#[cfg(feature = "png")]
fn decode_with_image_crate(
    bytes: &[u8],
    check_size: &dyn Fn(u32, u32) -> Result<(), MapError>,
    img_err: &dyn Fn(String) -> MapError,
) -> Result<Pixels, MapError> {
    let format = image::guess_format(bytes).map_err(|e| img_err(e.to_string()))?;
    let reader = || image::ImageReader::with_format(std::io::Cursor::new(bytes), format);
    // The size first (from the header), so a wrong or huge image is refused before decoding.
    let (w, h) = reader()
        .into_dimensions()
        .map_err(|e| img_err(e.to_string()))?;
    check_size(w, h)?;
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(w);
    limits.max_image_height = Some(h);
    limits.max_alloc = Some(MAX_CELLS * 8);
    let mut r = reader();
    r.limits(limits);
    let img = r.decode().map_err(|e| img_err(e.to_string()))?;
    if (img.width(), img.height()) != (w, h) {
        return Err(img_err(format!(
            "the header says {w}×{h}, the data {}×{}",
            img.width(),
            img.height()
        )));
    }
    Ok(Pixels {
        width: w as usize,
        height: h as usize,
        has_alpha: img.color().has_alpha(),
        rgba16: img.to_rgba16().pixels().map(|p| p.0).collect(),
    })
}

impl Pixels {
    /// The cells an image makes obstacles, row-major from the map's bottom row
    /// (`blocked[iy * width + ix]`): every cell not free by ROS's rules for `mode`
    /// (see the [module docs](super)).
    pub(super) fn blocked(&self, mode: MapMode, negate: bool, free_thresh: f64) -> Vec<bool> {
        let (width, height, has_alpha) = (self.width, self.height, self.has_alpha);
        let mut blocked = vec![true; width * height];
        for (i, pixel) in self.rgba16.iter().enumerate() {
            let (px, py) = (i % width, i / width);
            let [r, g, b, a] = pixel.map(|c| f64::from(c) / 65535.0);
            let shade = if mode == MapMode::Trinary && has_alpha {
                (r + g + b + a) / 4.0
            } else {
                (r + g + b) / 3.0
            };
            let free = match mode {
                MapMode::Trinary | MapMode::Scale => {
                    let p = if negate { shade } else { 1.0 - shade };
                    let opaque = !(mode == MapMode::Scale && has_alpha && a < 1.0);
                    // Free iff p < free_thresh (<= occupied_thresh): occupied
                    // (p > occupied_thresh), unknown and intermediate cells all block.
                    opaque && p < free_thresh
                }
                MapMode::Raw => {
                    let v = (shade * 255.0).round();
                    (0.0..=100.0).contains(&v) && v / 100.0 < free_thresh
                }
            };
            // Image row 0 is the top of the map.
            let iy = height - 1 - py;
            blocked[iy * width + px] = !free;
        }
        blocked
    }
}
