//! Every kind of bad map gives a `MapError` naming the file and the field (or
//! line), what was found and what is allowed — never a panic.

use std::path::{Path, PathBuf};

use emrl::env::robot_nav::{load_map, MapError, RobotNavError, RobotNavParams};

const GOOD: &str = "image: ok.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n";

fn write_pgm(path: &Path, w: usize, h: usize, value: u8) {
    let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
    bytes.extend(std::iter::repeat_n(value, w * h));
    std::fs::write(path, bytes).unwrap();
}

struct Dir(tempfile::TempDir);

impl Dir {
    fn new() -> Dir {
        let d = tempfile::tempdir().unwrap();
        write_pgm(&d.path().join("ok.pgm"), 40, 30, 254);
        Dir(d)
    }
    /// Writes `name.yaml` with `body` and loads it.
    fn load(&self, name: &str, body: &str) -> (PathBuf, MapError) {
        let y = self.0.path().join(format!("{name}.yaml"));
        std::fs::write(&y, body).unwrap();
        let e = load_map(&y).expect_err(name);
        (y, e)
    }
}

/// `GOOD` with `key`'s line replaced by `line` (or removed if empty), plus `extra`.
fn with(key: &str, line: &str) -> String {
    let mut out: String = GOOD
        .lines()
        .filter(|l| !l.starts_with(&format!("{key}:")))
        .map(|l| format!("{l}\n"))
        .collect();
    if !line.is_empty() {
        out.push_str(line);
        out.push('\n');
    }
    out
}

/// Asserts a field error naming the file and the field, with the needles in the message.
fn assert_field(dir: &Dir, name: &str, body: &str, field: &str, needles: &[&str]) {
    let (y, e) = dir.load(name, body);
    let msg = e.to_string();
    match &e {
        MapError::Field { file, field: f, .. } => assert!(
            file == &y.display().to_string() && f == field,
            "{name}: {msg}"
        ),
        other => panic!("{name}: expected a field error on `{field}`, got {other:?}"),
    }
    assert!(
        msg.contains(&*y.display().to_string()) && msg.contains(&format!("`{field}`")),
        "{name}: {msg}"
    );
    for n in needles {
        assert!(msg.contains(n), "{name}: '{n}' missing from: {msg}");
    }
    assert_eq!(msg.lines().count(), 1, "{msg}");
}

#[test]
fn a_good_map_loads() {
    let d = Dir::new();
    let y = d.0.path().join("good.yaml");
    std::fs::write(&y, format!("{GOOD}width: 40\nheight: 30\n")).unwrap();
    let m = load_map(&y).unwrap();
    assert_eq!((m.grid.width(), m.grid.height()), (40, 30));
}

#[test]
fn unknown_keys_are_refused_with_a_suggestion() {
    let d = Dir::new();
    let (y, e) = d.load("typo", &format!("{GOOD}mdoe: scale\n"));
    assert_eq!(
        e,
        MapError::UnknownKey {
            file: y.display().to_string(),
            key: "mdoe".into(),
            line: Some(GOOD.lines().count() + 1),
            suggestion: Some("mode".into())
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("typo.yaml")
            && msg.contains(&format!(
                "line {}: an unknown key (4 characters, not shown)",
                GOOD.lines().count() + 1
            ))
            && msg.contains("did you mean `mode`")
            && msg.contains("occupied_thresh"),
        "{msg}"
    );
    // #26: the key itself is not quoted (a line of any file can read as one).
    assert!(!msg.contains("mdoe"), "{msg}");
    let (_, e) = d.load("typo2", &with("free_thresh", "free_tresh: 0.196"));
    assert!(
        matches!(&e, MapError::UnknownKey { key, suggestion: Some(s), .. } if key == "free_tresh" && s == "free_thresh"),
        "{e}"
    );
    let (_, e) = d.load("far", &format!("{GOOD}colour: blue\n"));
    assert!(
        matches!(&e, MapError::UnknownKey { key, suggestion: None, .. } if key == "colour"),
        "{e}"
    );
    // A non-string key is refused too, by its line.
    let (_, e) = d.load("numkey", &format!("{GOOD}3: x\n"));
    assert!(
        matches!(&e, MapError::UnknownKey { .. }) && e.to_string().contains("unknown key"),
        "{e}"
    );
}

#[test]
fn wrong_types_name_the_field_and_what_was_found() {
    let d = Dir::new();
    assert_field(
        &d,
        "res_str",
        &with("resolution", "resolution: fine"),
        "resolution",
        &["string \"fine\"", "> 0"],
    );
    assert_field(
        &d,
        "res_list",
        &with("resolution", "resolution: [0.1]"),
        "resolution",
        &["list", "> 0"],
    );
    assert_field(
        &d,
        "origin_str",
        &with("origin", "origin: here"),
        "origin",
        &["\"here\"", "three finite numbers"],
    );
    assert_field(
        &d,
        "origin_item",
        &with("origin", "origin: [0, zero, 0]"),
        "origin",
        &["\"zero\""],
    );
    assert_field(
        &d,
        "origin_map",
        &with("origin", "origin: {x: 1}"),
        "origin",
        &["mapping"],
    );
    assert_field(
        &d,
        "image_num",
        &with("image", "image: 7"),
        "image",
        &["number 7", "PGM or PNG"],
    );
    assert_field(
        &d,
        "negate_str",
        &with("negate", "negate: \"yes\""),
        "negate",
        &["\"yes\"", "0 or 1"],
    );
    assert_field(
        &d,
        "mode_num",
        &format!("{GOOD}mode: 3\n"),
        "mode",
        &["number 3", "trinary"],
    );
    assert_field(
        &d,
        "thresh_bool",
        &with("occupied_thresh", "occupied_thresh: true"),
        "occupied_thresh",
        &["boolean true", "[0, 1]"],
    );
    assert_field(
        &d,
        "target_str",
        &format!("{GOOD}target: box\n"),
        "target",
        &["\"box\"", "four numbers"],
    );
    assert_field(
        &d,
        "width_float",
        &format!("{GOOD}width: 40.5\n"),
        "width",
        &["40.5", "integer >= 1"],
    );
    assert_field(
        &d,
        "height_neg",
        &format!("{GOOD}height: -3\n"),
        "height",
        &["-3", "integer >= 1"],
    );
    assert_field(
        &d,
        "width_zero",
        &format!("{GOOD}width: 0\n"),
        "width",
        &["integer >= 1"],
    );
    // Missing required keys, and a null value.
    for key in [
        "image",
        "resolution",
        "origin",
        "negate",
        "occupied_thresh",
        "free_thresh",
    ] {
        assert_field(&d, &format!("no_{key}"), &with(key, ""), key, &["missing"]);
    }
    assert_field(
        &d,
        "null_res",
        &with("resolution", "resolution:"),
        "resolution",
        &["missing"],
    );
    // Not a mapping at all, and broken YAML (the message gives the line).
    let (_, e) = d.load("list", "- image: ok.pgm\n");
    assert!(
        matches!(&e, MapError::Yaml { .. })
            && e.to_string().contains("list.yaml")
            && e.to_string().contains("mapping"),
        "{e}"
    );
    let (_, e) = d.load("broken", "image: ok.pgm\nresolution: [0.1\n");
    assert!(
        matches!(&e, MapError::Yaml { .. })
            && e.to_string().contains("broken.yaml")
            && e.to_string().contains("line"),
        "{e}"
    );
    // A repeated key: its line, not its name (#26: a file's content is not quoted).
    let (_, e) = d.load("dup", &format!("{GOOD}resolution: 0.2\n"));
    assert!(
        matches!(&e, MapError::Yaml { .. })
            && e.to_string().contains(&format!(
                "line {}: a key is given twice",
                GOOD.lines().count() + 1
            )),
        "{e}"
    );
}

#[test]
fn out_of_range_numbers_are_refused() {
    let d = Dir::new();
    assert_field(
        &d,
        "res_nan",
        &with("resolution", "resolution: .nan"),
        "resolution",
        &["NaN", "> 0"],
    );
    assert_field(
        &d,
        "res_inf",
        &with("resolution", "resolution: .inf"),
        "resolution",
        &["inf"],
    );
    assert_field(
        &d,
        "res_huge",
        &with("resolution", "resolution: 1e400"),
        "resolution",
        &[],
    );
    assert_field(
        &d,
        "res_sub",
        &with("resolution", "resolution: 5e-324"),
        "resolution",
        &[],
    );
    assert_field(
        &d,
        "res_neg",
        &with("resolution", "resolution: -0.1"),
        "resolution",
        &["-0.1"],
    );
    assert_field(
        &d,
        "origin_nan",
        &with("origin", "origin: [.nan, 0, 0]"),
        "origin",
        &["NaN"],
    );
    assert_field(
        &d,
        "yaw",
        &with("origin", "origin: [0, 0, 1.5]"),
        "origin",
        &["yaw 1.5"],
    );
    assert_field(
        &d,
        "free_big",
        &with("free_thresh", "free_thresh: 7"),
        "free_thresh",
        &["7", "[0, 1]"],
    );
    assert_field(
        &d,
        "occ_nan",
        &with("occupied_thresh", "occupied_thresh: .nan"),
        "occupied_thresh",
        &["NaN"],
    );
    assert_field(
        &d,
        "negate_2",
        &with("negate", "negate: 2"),
        "negate",
        &["2", "0 or 1"],
    );
    assert_field(
        &d,
        "mode_fancy",
        &format!("{GOOD}mode: fancy\n"),
        "mode",
        &["\"fancy\"", "trinary, scale, raw"],
    );
    // The extent overflows: origin near f64::MAX.
    assert_field(
        &d,
        "extent",
        &with("origin", "origin: [1.7e308, 0, 0]").replace("resolution: 0.1", "resolution: 1e307"),
        "resolution",
        &["extent"],
    );
}

#[test]
fn missing_unreadable_and_wrong_size_images() {
    let d = Dir::new();
    let (y, e) = d.load("gone", &with("image", "image: gone.pgm"));
    assert!(
        matches!(&e, MapError::ImageRead { file, image, .. } if *file == y.display().to_string() && image == "gone.pgm"),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("gone.yaml") && msg.contains("`image`") && msg.contains("gone.pgm"),
        "{msg}"
    );
    // A folder and a device are not read (a device would be read without end).
    std::fs::create_dir(d.0.path().join("folder.pgm")).unwrap();
    let (_, e) = d.load("folder", &with("image", "image: folder.pgm"));
    assert!(
        matches!(&e, MapError::ImageRead { .. }) && e.to_string().contains("not a regular file"),
        "{e}"
    );
    let (_, e) = d.load("zero", &with("image", "image: /dev/zero"));
    assert!(
        matches!(&e, MapError::ImageRead { .. }) && e.to_string().contains("not a regular file"),
        "{e}"
    );
    // The YAML itself on a device or a folder.
    for p in ["/dev/zero", "/"] {
        let e = load_map(Path::new(p)).unwrap_err();
        assert!(
            matches!(&e, MapError::Read { file, .. } if file == p),
            "{e}"
        );
    }
    // Not UTF-8.
    let y = d.0.path().join("latin1.yaml");
    std::fs::write(&y, b"image: \xe9.pgm\n").unwrap();
    assert!(
        matches!(load_map(&y), Err(MapError::Read { message, .. }) if message.contains("UTF-8"))
    );
    // Width / height that disagree with the image.
    let (y, e) = d.load("wide", &format!("{GOOD}width: 50\n"));
    assert_eq!(
        e,
        MapError::SizeMismatch {
            file: y.display().to_string(),
            field: "width".into(),
            image: "ok.pgm".into(),
            width: 40,
            height: 30,
            said: 50
        }
    );
    let msg = e.to_string();
    assert!(
        msg.contains("wide.yaml")
            && msg.contains("`width`")
            && msg.contains("image `ok.pgm` is 40×30 cells, the YAML says width: 50"),
        "{msg}"
    );
    let (_, e) = d.load("tall", &format!("{GOOD}width: 40\nheight: 31\n"));
    assert!(
        e.to_string()
            .contains("is 40×30 cells, the YAML says height: 31"),
        "{e}"
    );
    // A header claiming a huge image is refused before decoding.
    std::fs::write(
        d.0.path().join("huge.pgm"),
        b"P5\n100000 100000\n255\n\x00\x00",
    )
    .unwrap();
    let (_, e) = d.load("huge", &with("image", "image: huge.pgm"));
    assert!(
        matches!(&e, MapError::Image { .. }) && e.to_string().contains("100000×100000"),
        "{e}"
    );
    // A truncated PNG, and an empty file.
    std::fs::write(d.0.path().join("cut.png"), b"\x89PNG\r\n\x1a\n\x00\x00").unwrap();
    let (_, e) = d.load("cut", &with("image", "image: cut.png"));
    assert!(
        matches!(&e, MapError::Image { file, image, .. } if file.ends_with("cut.yaml") && image == "cut.png"),
        "{e}"
    );
    std::fs::write(d.0.path().join("empty.pgm"), b"").unwrap();
    let (_, e) = d.load("empty", &with("image", "image: empty.pgm"));
    assert!(matches!(&e, MapError::Image { .. }), "{e}");
}

#[test]
fn targets_off_the_map_or_in_an_obstacle_and_maps_without_free_cells() {
    let d = Dir::new();
    // Off the map (the map is 4 m × 3 m).
    assert_field(
        &d,
        "t_off",
        &format!("{GOOD}target: [3.5, 2.5, 4.5, 3.5]\n"),
        "target",
        &["off the map", "extent"],
    );
    assert_field(
        &d,
        "t_inv",
        &format!("{GOOD}target: [2, 2, 1, 1]\n"),
        "target",
        &["xmin < xmax"],
    );
    assert_field(
        &d,
        "t_short",
        &format!("{GOOD}target: [1, 1, 2]\n"),
        "target",
        &["four numbers"],
    );
    // In an obstacle: a map with a black left half, the target inside it.
    let mut bytes = b"P5\n40 30\n255\n".to_vec();
    for _ in 0..30 {
        bytes.extend(std::iter::repeat_n(0u8, 20));
        bytes.extend(std::iter::repeat_n(254u8, 20));
    }
    std::fs::write(d.0.path().join("half.pgm"), bytes).unwrap();
    let y = d.0.path().join("t_obst.yaml");
    std::fs::write(
        &y,
        format!(
            "{}target: [0.5, 0.5, 1.5, 1.5]\n",
            with("image", "image: half.pgm")
        ),
    )
    .unwrap();
    let e = RobotNavParams {
        map: y.display().to_string(),
        ..RobotNavParams::default()
    }
    .build(0)
    .unwrap_err();
    match &e {
        RobotNavError::Map(MapError::Field {
            file, field, found, ..
        }) => {
            assert!(
                *file == y.display().to_string()
                    && field == "target"
                    && found.contains("inside an obstacle"),
                "{e}"
            )
        }
        other => panic!("expected a target field error, got {other:?}"),
    }
    // No free cell.
    write_pgm(&d.0.path().join("black.pgm"), 5, 5, 0);
    let (y, e) = d.load("black", &with("image", "image: black.pgm"));
    assert_eq!(
        e,
        MapError::NoFreeCell {
            file: y.display().to_string()
        }
    );
    assert!(e.to_string().contains("black.yaml") && e.to_string().contains("no free cell"));
}

#[test]
fn messages_stay_on_one_line_for_names_with_newlines() {
    // Found by the `maps` fuzz target: a block scalar as the image name.
    let d = Dir::new();
    let (_, e) = d.load(
        "nl_image",
        &format!("{}width: 12\n", with("image", "image: |\n  ok.pgm")),
    );
    assert!(matches!(&e, MapError::ImageRead { .. }), "{e:?}");
    assert_eq!(e.to_string().lines().count(), 1, "{e}");
    assert!(e.to_string().contains("ok.pgm\\n"), "{e}");
    // A key that is not a plain name is not shown at all (#26).
    let (_, e) = d.load("nl_key", &format!("{GOOD}\"a\\nb\": 1\n"));
    assert!(matches!(&e, MapError::OddKey { chars: 3, .. }), "{e:?}");
    assert_eq!(e.to_string().lines().count(), 1, "{e}");
}

#[test]
fn pgm_errors_name_the_file_and_other_formats_name_the_feature() {
    let d = Dir::new();
    // A PGM sample above its maxval: the strict reader says where.
    std::fs::write(d.0.path().join("over.pgm"), b"P5\n2 1\n100\n\x00\x65").unwrap();
    let (_, e) = d.load("over", &with("image", "image: over.pgm"));
    let msg = e.to_string();
    assert!(
        matches!(&e, MapError::Image { file, image, .. } if file.ends_with("over.yaml") && image == "over.pgm")
            && msg.contains("row 0, column 1: found 101, allowed an integer in 0..=100"),
        "{msg}"
    );
    // A PPM: decoded with the `png` feature, refused naming it without.
    let mut ppm = b"P6\n40 30\n255\n".to_vec();
    ppm.extend(std::iter::repeat_n(254u8, 40 * 30 * 3));
    std::fs::write(d.0.path().join("colour.ppm"), ppm).unwrap();
    let y = d.0.path().join("colour.yaml");
    std::fs::write(&y, with("image", "image: colour.ppm")).unwrap();
    let r = load_map(&y);
    if cfg!(feature = "png") {
        assert!(r.is_ok(), "{:?}", r.err());
    } else {
        let e = r.unwrap_err();
        assert!(
            e.to_string()
                .contains("map format PPM needs emrl's `png` feature"),
            "{e}"
        );
    }
    std::fs::write(d.0.path().join("pic.png"), b"\x89PNG\r\n\x1a\n\x00\x00").unwrap();
    let (_, e) = d.load("pic", &with("image", "image: pic.png"));
    assert!(matches!(&e, MapError::Image { .. }), "{e}");
    assert_eq!(
        e.to_string()
            .contains("map format PNG needs emrl's `png` feature"),
        !cfg!(feature = "png"),
        "{e}"
    );
}

/// Deeply nested brackets are refused by a linear scan before the YAML parser, whose
/// time grows with the square of the depth (#26 item 8: 200 KB took 46 s); brackets
/// inside quotes and comments do not count, and a map's own nesting is accepted.
#[test]
fn deeply_nested_brackets_are_refused_fast_and_by_position() {
    let d = Dir::new();
    let n = 100_000;
    let body = format!(
        "image: ok.pgm\nresolution: {}{}\n",
        "[".repeat(n),
        "]".repeat(n)
    );
    let t = std::time::Instant::now();
    let (_, e) = d.load("deep", &body);
    let took = t.elapsed();
    let msg = e.to_string();
    assert!(matches!(e, MapError::Yaml { .. }), "{msg}");
    assert!(
        msg.contains("nested deeper than 32 at line 2, column 45"),
        "{msg}"
    );
    assert!(took.as_secs_f64() < 2.0, "took {took:?}");
    // Quoted or commented brackets are not nesting: the file loads.
    let deep = "[".repeat(40);
    let ok = format!("{GOOD}# {deep}\nmode: 'trinary{deep}'\n");
    let y = d.0.path().join("quoted.yaml");
    std::fs::write(&y, ok).unwrap();
    if let Err(e) = load_map(&y) {
        assert!(!e.to_string().contains("nested deeper"), "{e}");
    }
}

/// #26 (item 11's rule, leftovers): a map YAML's unknown or repeated key and a PGM
/// header's bytes are not quoted in errors (the path may name any file): the file,
/// the position and what is wrong.
#[test]
fn yaml_keys_and_pgm_header_bytes_are_not_quoted() {
    let d = Dir::new();
    // Repeated key: serde_yaml's message quotes it.
    let (y, e) = d.load("dup", &format!("{GOOD}secretkey: 1\nsecretkey: 2\n"));
    let msg = e.to_string();
    assert!(
        msg.contains(&*y.display().to_string())
            && msg.contains("line ")
            && msg.contains("a key is given twice"),
        "{msg}"
    );
    assert!(!msg.contains("secretkey"), "{msg}");
    // Unknown key: its line and length, not its text.
    let (_, e) = d.load("unk", &format!("{GOOD}secretkey: 1\n"));
    let msg = e.to_string();
    assert!(
        msg.contains("an unknown key (9 characters, not shown)"),
        "{msg}"
    );
    assert!(!msg.contains("secretkey"), "{msg}");
    // PGM header fields that are not numbers: their length, not their bytes.
    for (name, bytes) in [
        ("word", &b"P5 secretword 1 255\n\x00"[..]),
        ("sep", &b"P5\n1 1\n255secret\x00"[..]),
        ("magic", &b"P5secret 1 1 255\n\x00"[..]),
    ] {
        std::fs::write(d.0.path().join(format!("{name}.pgm")), bytes).unwrap();
        let (_, e) = d.load(name, &with("image", &format!("image: {name}.pgm")));
        let msg = e.to_string();
        assert!(
            matches!(&e, MapError::Image { .. }) && msg.contains("not shown"),
            "{name}: {msg}"
        );
        assert!(!msg.contains("secret"), "{name}: {msg}");
    }
}
