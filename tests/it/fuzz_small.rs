//! The fuzz targets of `examples/fuzz` at a small case count (seconds), plus
//! proptest properties over arbitrary bytes and strings: the map loader, the
//! domain tables and the `--set` parser never panic, and a built domain never
//! gives a non-finite observation or reward. The long runs (≥ 1,000,000 inputs
//! per target) are `cargo run --release --example fuzz -- all 1000000`.

#[path = "../../examples/fuzz/targets.rs"]
mod targets;

use std::panic::{catch_unwind, AssertUnwindSafe};

use emrl::env::robot_nav::map::load_map_from_parts;
use emrl::env::DomainSpec;
use emrl::seed::{derive_seed, rng_from_seed};
use proptest::prelude::*;

/// Runs `n` inputs of `target` (seed 1, so the test and the default long run
/// (seed 0) see different inputs) and returns the panics with their input index.
fn run(target: &str, n: u64) -> Vec<(u64, String)> {
    let mut fuzz = targets::Fuzz::new();
    let mut panics = Vec::new();
    for i in 0..n {
        let mut rng = rng_from_seed(derive_seed(1, &[target.into(), i.into()]));
        if let Err(p) = catch_unwind(AssertUnwindSafe(|| fuzz.run(target, &mut rng))) {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()));
            panics.push((i, msg.unwrap_or_default()));
        }
    }
    // The generators reach past the first check: some inputs are accepted.
    assert!(fuzz.accepted > 0, "{target}: no input was accepted in {n}");
    panics
}

#[test]
fn fuzz_yaml_bytes_small() {
    assert_eq!(run("yaml", 3000), vec![]);
}

#[test]
fn fuzz_mutated_maps_and_images_small() {
    assert_eq!(run("maps", 1500), vec![]);
}

#[test]
fn fuzz_domain_tables_small() {
    assert_eq!(run("domains", 1000), vec![]);
}

#[test]
fn fuzz_mutated_experiment_files_small() {
    assert_eq!(run("experiments", 400), vec![]);
}

#[test]
fn fuzz_mutated_saved_agents_small() {
    assert_eq!(run("saved", 300), vec![]);
}

#[test]
fn fuzz_slurm_script_values_small() {
    assert_eq!(run("slurm", 300), vec![]);
}

#[test]
fn fuzz_set_strings_small() {
    assert_eq!(run("set", 1000), vec![]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn any_yaml_text_gives_a_map_or_an_error(text in any::<String>()) {
        let image = targets::good_pgm();
        let _ = load_map_from_parts("p.yaml", &text, |_| Ok(image));
    }

    #[test]
    fn any_image_bytes_give_a_map_or_an_error_naming_the_file(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let yaml = targets::GOOD_YAML.replace("width: 12\nheight: 10\n", "");
        if let Err(e) = load_map_from_parts("p.yaml", &yaml, |_| Ok(bytes)) {
            prop_assert!(e.to_string().starts_with("p.yaml: "), "{}", e);
        }
    }

    #[test]
    fn any_pgm_payload_after_a_good_header(w in 0u32..20, h in 0u32..20, data in proptest::collection::vec(any::<u8>(), 0..500)) {
        let mut bytes = format!("P5\n{w} {h}\n255\n").into_bytes();
        bytes.extend(data);
        let yaml = targets::GOOD_YAML.replace("width: 12\nheight: 10\n", "").replace("target: [4.0, 3.0, 5.0, 4.0]\n", "");
        let _ = load_map_from_parts("p.yaml", &yaml, |_| Ok(bytes));
    }

    #[test]
    fn any_set_items_give_a_table_or_an_error(items in proptest::collection::vec(any::<String>(), 0..4), env in 0usize..4) {
        let env = emrl::env::ENV_NAMES[env];
        if let Ok(table) = emrl::settings::settings_table(&items) {
            if let Ok(spec) = DomainSpec::from_table(env, &table) {
                prop_assert!(spec.build().is_ok());
            }
        }
    }
}
