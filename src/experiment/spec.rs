//! Experiment files: one TOML file per figure of the paper (or a user's own).
//!
//! A file names the domain and its parameters, the methods and theirs, the number
//! of trials and episodes, the measure and the seed. The shipped files are
//! embedded in the binary ([`shipped`]), so `emrl reproduce <ID>` works from any
//! directory. Every table is parsed with `deny_unknown_fields`; errors name the
//! file and the field.
//!
//! ```toml
//! id = "my-chain"
//! title = "LSTD on a 13-state chain"
//! claim = "…"                     # the paper's claim, for the report
//! trials = 30
//! episodes = 100
//! seed = 1
//! policy = "uniform-random"        # optional: policy evaluation
//! [measure]
//! kind = "rmse"                    # or kind = "return", window = 100
//! [domain]
//! env = "boyan-chain"
//! n = 13
//! [[methods]]
//! method = "lstd"
//! label = "lstd"
//! [methods.params]
//! …                                # the method's params struct
//! [quick]                          # smoke-scale overrides for --quick
//! trials = 2
//! episodes = 10
//! ```

use serde::{Deserialize, Serialize};
use std::collections::BTreeSet;

pub use super::errors::ExperimentError;

/// The largest `trials` a run may have (the file's, `[quick]`'s or `--trials`).
pub const MAX_TRIALS: usize = 100_000;
/// The largest `episodes` a run may have.
pub const MAX_EPISODES: usize = 10_000_000;
/// The most episode records of a run (methods × trials × episodes): they are held in
/// memory to assemble `episodes.csv` (about 150 bytes each, so about 1.5 GB at the limit).
pub const MAX_RECORDS: usize = 10_000_000;
/// The longest `id` and method `label` (characters): they name a folder and files
/// (`<out>/<id>/`, `trials/<label>/`, `policy-<label>.png` and their temporary names),
/// which must fit the 255 bytes a file name may have.
pub const MAX_NAME_LEN: usize = 100;
/// The most points per dimension of a `[policy_map]` grid (as `emrl policy-map --grid`).
pub const MAX_POLICY_GRID: usize = 500;

/// What the experiment measures per episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Measure {
    /// Per episode `e`, the mean undiscounted return of episodes `e−window+1..e`
    /// (of `1..e` while `e < window`): the paper's "mean return of the last N episodes".
    Return { window: usize },
    /// RMSE of `V(s) = Q(s, 0)` against the domain's true `V` over its reference
    /// states (the chain's states 1..N), measured after each episode.
    Rmse,
}

impl Measure {
    /// Whether a larger value is better (returns) or a smaller one (errors).
    pub fn higher_is_better(&self) -> bool {
        matches!(self, Measure::Return { .. })
    }
    /// A short label for axes and reports.
    pub fn label(&self) -> String {
        match self {
            Measure::Return { window } => format!("mean return of the last {window} episodes"),
            Measure::Rmse => "RMSE of V against the true V".to_string(),
        }
    }
}

/// One method of an experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodEntry {
    /// The method's name: `random`, `online-em`, `lstd`, `online-lspi`, `sarsa-lambda`.
    pub method: String,
    /// The name in results (defaults to `method`); unique within the experiment.
    #[serde(default)]
    pub label: Option<String>,
    /// The method's parameters (its params struct, as TOML).
    #[serde(default)]
    pub params: toml::Table,
}

impl MethodEntry {
    pub fn label(&self) -> &str {
        self.label.as_deref().unwrap_or(&self.method)
    }
}

/// Smoke-scale overrides applied by `--quick`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Quick {
    #[serde(default)]
    pub trials: Option<usize>,
    #[serde(default)]
    pub episodes: Option<usize>,
}

/// Which statistic the claim check compares.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckOn {
    /// The measure at the last episode.
    #[default]
    Final,
    /// The measure averaged over all episodes (area under the curve: "converges faster").
    Mean,
}

/// The explicit check of the paper's claim: `better` beats `than` on the measure.
/// Non-overlapping 95% CIs in the claimed direction → holds; overlapping → not
/// resolved; non-overlapping the other way → does not hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClaimCheck {
    pub better: String,
    pub than: String,
    #[serde(default)]
    pub on: CheckOn,
}

/// Record the greedy policy of one trial on a grid of free positions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyMapSpec {
    /// Grid points per dimension (x, y).
    #[serde(deserialize_with = "crate::params::exact_array")]
    pub grid: [usize; 2],
    /// Which trial's agent is recorded (default 0).
    #[serde(default)]
    pub trial: usize,
}

/// An experiment file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentSpec {
    pub id: String,
    pub title: String,
    /// The paper's claim, quoted in the report.
    #[serde(default)]
    pub claim: String,
    /// Settings the paper does not give and what this file chose (for the report).
    #[serde(default)]
    pub notes: Vec<String>,
    pub trials: usize,
    pub episodes: usize,
    pub seed: u64,
    pub measure: Measure,
    /// The domain (a `DomainSpec` table, tagged by `env`).
    pub domain: toml::Table,
    /// A policy folded into the domain for policy evaluation (`uniform-random`).
    #[serde(default)]
    pub policy: Option<String>,
    pub methods: Vec<MethodEntry>,
    #[serde(default)]
    pub quick: Option<Quick>,
    #[serde(default)]
    pub check: Option<ClaimCheck>,
    #[serde(default)]
    pub policy_map: Option<PolicyMapSpec>,
}

impl ExperimentSpec {
    /// Parses and checks an experiment file; `file` names it in errors.
    pub fn parse(file: &str, text: &str) -> Result<Self, ExperimentError> {
        let spec: ExperimentSpec = serde_path_to_error::deserialize(toml::Deserializer::new(text))
            .map_err(|e| ExperimentError::Parse {
                file: file.to_string(),
                message: toml_message(text, e),
            })?;
        spec.check_fields(file)?;
        Ok(spec)
    }

    /// Structural checks (the domain and methods are checked by building them: see
    /// [`super::registry::validate`]).
    pub fn check_fields(&self, file: &str) -> Result<(), ExperimentError> {
        let bad = |field: &str, message: String| ExperimentError::Invalid {
            file: file.to_string(),
            field: field.to_string(),
            message,
        };
        if self.id.chars().count() > MAX_NAME_LEN {
            return Err(bad(
                "id",
                format!(
                    "found {} characters, allowed at most {MAX_NAME_LEN} (it names the results directory)",
                    self.id.chars().count()
                ),
            ));
        }
        if self.id.is_empty()
            || !self
                .id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
        {
            return Err(bad("id", format!("found '{}', allowed letters, digits, '-' and '_' (it names the results directory)", self.id)));
        }
        if self.trials == 0 {
            return Err(bad("trials", "found 0, allowed an integer >= 1".into()));
        }
        if self.episodes == 0 {
            return Err(bad("episodes", "found 0, allowed an integer >= 1".into()));
        }
        if let Measure::Return { window } = self.measure {
            if window == 0 {
                return Err(bad(
                    "measure.window",
                    "found 0, allowed an integer >= 1".into(),
                ));
            }
        }
        if let Some(q) = &self.quick {
            if q.trials == Some(0) || q.episodes == Some(0) {
                return Err(bad("quick", "trials and episodes must be >= 1".into()));
            }
        }
        let quick = self.quick.clone().unwrap_or_default();
        for (t, e, t_field, e_field) in [
            (self.trials, self.episodes, "trials", "episodes"),
            (
                quick.trials.unwrap_or(self.trials),
                quick.episodes.unwrap_or(self.episodes),
                "quick.trials",
                "quick.episodes",
            ),
        ] {
            check_scale(self.methods.len(), t, e, t_field, e_field).map_err(|(f, m)| bad(&f, m))?;
        }
        if self.methods.is_empty() {
            return Err(bad(
                "methods",
                "no [[methods]] entry; add at least one".into(),
            ));
        }
        let mut labels: BTreeSet<String> = BTreeSet::new();
        for (i, m) in self.methods.iter().enumerate() {
            let l = m.label();
            if l.chars().count() > MAX_NAME_LEN {
                return Err(bad(
                    &format!("methods[{i}].label"),
                    format!(
                        "found {} characters, allowed at most {MAX_NAME_LEN} (it names a folder)",
                        l.chars().count()
                    ),
                ));
            }
            if l.is_empty()
                || !l
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            {
                return Err(bad(
                    &format!("methods[{i}].label"),
                    format!("found '{l}', allowed letters, digits, '-', '_', '.'"),
                ));
            }
            if l.starts_with('.') {
                return Err(bad(
                    &format!("methods[{i}].label"),
                    format!("found '{l}', allowed letters, digits, '-', '_', '.' not first (it names a folder)"),
                ));
            }
            // Labels name folders: unique also where file names ignore case.
            if let Some(other) = labels.iter().find(|o| o.eq_ignore_ascii_case(l)) {
                return Err(bad(
                    &format!("methods[{i}].label"),
                    if other == l {
                        format!("'{l}' is used twice; labels must be unique")
                    } else {
                        format!("'{l}' and '{other}' differ only in case; labels must differ in more (they name folders)")
                    },
                ));
            }
            labels.insert(l.to_string());
        }
        if let Some(c) = &self.check {
            for (field, l) in [("check.better", &c.better), ("check.than", &c.than)] {
                if !labels.contains(l.as_str()) {
                    let known: Vec<&str> = labels.iter().map(|s| s.as_str()).collect();
                    return Err(bad(
                        field,
                        format!("'{l}' is not a method label; labels: {}", known.join(", ")),
                    ));
                }
            }
        }
        if let Some(p) = &self.policy_map {
            if p.grid.iter().any(|&g| !(2..=MAX_POLICY_GRID).contains(&g)) {
                return Err(bad(
                    "policy_map.grid",
                    format!(
                        "found {:?}, allowed two integers in 2..={MAX_POLICY_GRID}",
                        p.grid
                    ),
                ));
            }
            if p.trial >= self.trials {
                return Err(bad(
                    "policy_map.trial",
                    format!("found {}, allowed < trials ({})", p.trial, self.trials),
                ));
            }
        }
        Ok(())
    }

    /// The trials and episodes to run ([`Self::scale`]), checked against the limits
    /// ([`MAX_TRIALS`], [`MAX_EPISODES`], [`MAX_RECORDS`]); an error names `file` and
    /// the field, or the option (`--trials`, `--episodes`) the value came from.
    pub fn checked_scale(
        &self,
        file: &str,
        quick: bool,
        trials: Option<usize>,
        episodes: Option<usize>,
    ) -> Result<(usize, usize), ExperimentError> {
        let (t, e) = self.scale(quick, trials, episodes);
        let from_quick = |q: Option<usize>| quick && q.is_some();
        let q = self.quick.clone().unwrap_or_default();
        let t_field = if trials.is_some() {
            "--trials"
        } else if from_quick(q.trials) {
            "quick.trials"
        } else {
            "trials"
        };
        let e_field = if episodes.is_some() {
            "--episodes"
        } else if from_quick(q.episodes) {
            "quick.episodes"
        } else {
            "episodes"
        };
        check_scale(self.methods.len(), t, e, t_field, e_field).map_err(|(field, message)| {
            ExperimentError::Invalid {
                file: file.to_string(),
                field,
                message,
            }
        })?;
        Ok((t, e))
    }

    /// The trials and episodes to run: the file's, then `--quick`'s, then explicit options.
    pub fn scale(
        &self,
        quick: bool,
        trials: Option<usize>,
        episodes: Option<usize>,
    ) -> (usize, usize) {
        let (mut t, mut e) = (self.trials, self.episodes);
        if quick {
            let q = self.quick.clone().unwrap_or_default();
            t = q.trials.unwrap_or(2.min(t));
            e = q.episodes.unwrap_or(10.min(e));
        }
        (trials.unwrap_or(t), episodes.unwrap_or(e))
    }
}

/// Checks a run's scale against the limits: `Err((field, message))`.
fn check_scale(
    methods: usize,
    trials: usize,
    episodes: usize,
    t_field: &str,
    e_field: &str,
) -> Result<(), (String, String)> {
    if trials > MAX_TRIALS {
        return Err((
            t_field.into(),
            format!("found {trials}, allowed 1..={MAX_TRIALS}"),
        ));
    }
    if episodes > MAX_EPISODES {
        return Err((
            e_field.into(),
            format!("found {episodes}, allowed 1..={MAX_EPISODES}"),
        ));
    }
    let records = methods.saturating_mul(trials).saturating_mul(episodes);
    if records > MAX_RECORDS {
        return Err((
            format!("{t_field} x {e_field}"),
            format!(
                "{methods} methods x {trials} trials x {episodes} episodes = {records} episode records, \
                 allowed at most {MAX_RECORDS} (they are held in memory); use fewer trials or episodes"
            ),
        ));
    }
    Ok(())
}

/// A TOML error as `line L, column C: message`, without toml's quote of the line: the
/// path may name any file, whose content an error must not show (#26).
fn toml_message(text: &str, e: serde_path_to_error::Error<toml::de::Error>) -> String {
    let path = e.path().to_string();
    let e = e.into_inner();
    let mut message = crate::params::one_line(&e.message());
    if path != "." && !message.contains(&format!("`{path}`")) {
        message = format!("{message} (in `{path}`)");
    }
    match e.span() {
        Some(span) => {
            let mut start = span.start.min(text.len());
            while !text.is_char_boundary(start) {
                start -= 1;
            }
            let before = &text[..start];
            let line = before.matches('\n').count() + 1;
            let column = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

/// The experiment files shipped with emrl, embedded: `(id, text)`.
pub fn shipped() -> &'static [(&'static str, &'static str)] {
    macro_rules! ship {
        ($($id:literal),* $(,)?) => {
            &[$(($id, include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/experiments/", $id, ".toml")))),*]
        };
    }
    ship!(
        "fig3-eval-13",
        "fig3-control-13",
        "fig3-eval-98",
        "fig3-control-98",
        "fig4-puddle",
        "fig4-mountain-car",
        "fig5-s1",
        "fig5-s2",
        "fig6-s1",
        "fig7-s2",
        "sweep-lspi-width-puddle",
        "sweep-lspi-width-mountain-car",
        "compare-readout-puddle",
        "compare-readout-mountain-car",
        "compare-exploration-puddle",
        "compare-exploration-mountain-car",
        "compare-width-puddle",
        "compare-width-mountain-car",
        "validate-sarsa-mountain-car",
        "beyond-cart-pole",
        "beyond-acrobot",
    )
}

/// Shipped experiments beyond the figures that `reproduce all` leaves out for their run
/// time, run by id: `beyond-acrobot` (online-EM in 6-D, ~30 minutes on 2 cores).
const BY_ID_ONLY: &[&str] = &["beyond-acrobot"];

/// The ids `reproduce all` runs, in order: the figures (3–7), the Sarsa(λ) validation
/// and `beyond-cart-pole`. The evidence behind the settings is shipped too and run by
/// id, as is `beyond-acrobot` ([`BY_ID_ONLY`]): the
/// `compare-*` experiments (online-EM's defaults; with their Eq. 24 variants at the
/// figures' scale they alone take ~15 minutes) and the `sweep-*` experiments (online
/// LSPI's RBF width, ~3.5 minutes), e.g. `emrl reproduce sweep-lspi-width-puddle`.
pub fn all_ids() -> Vec<&'static str> {
    shipped()
        .iter()
        .map(|(id, _)| *id)
        .filter(|id| {
            !id.starts_with("compare-") && !id.starts_with("sweep-") && !BY_ID_ONLY.contains(id)
        })
        .collect()
}

/// The shipped experiments beyond the figures that run by id only; `emrl report` adds
/// each whose results are on disk after [`all_ids`].
pub fn by_id_only() -> &'static [&'static str] {
    BY_ID_ONLY
}

/// Every shipped id: `all_ids()` and the evidence run by id.
pub fn shipped_ids() -> Vec<&'static str> {
    shipped().iter().map(|(id, _)| *id).collect()
}

/// The shipped experiment `id`, parsed.
pub fn shipped_spec(id: &str) -> Result<ExperimentSpec, ExperimentError> {
    match shipped().iter().find(|(i, _)| *i == id) {
        Some((i, text)) => ExperimentSpec::parse(&format!("experiments/{i}.toml"), text),
        None => {
            let ids = shipped_ids();
            let hint = crate::params::did_you_mean(id, &ids)
                .map(|s| format!(" (did you mean '{s}'?)"))
                .unwrap_or_default();
            Err(ExperimentError::UnknownId {
                id: id.to_string(),
                hint,
                known: ids.join(", "),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
id = "t"
title = "t"
trials = 3
episodes = 5
seed = 1
[measure]
kind = "return"
window = 2
[domain]
env = "x"
[[methods]]
method = "random"
"#;

    #[test]
    fn parses_a_minimal_file_and_applies_scales() {
        let s = ExperimentSpec::parse("t.toml", MIN).unwrap();
        assert_eq!(s.methods[0].label(), "random");
        assert_eq!(s.measure, Measure::Return { window: 2 });
        assert_eq!(s.scale(false, None, None), (3, 5));
        assert_eq!(s.scale(true, None, None), (2, 5));
        assert_eq!(s.scale(true, Some(7), Some(1)), (7, 1));
    }

    #[test]
    fn unknown_fields_and_bad_values_name_file_and_field() {
        let e = ExperimentSpec::parse("a.toml", &MIN.replace("seed = 1", "seed = 1\nsede = 2"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml") && e.contains("sede"), "{e}");
        let e = ExperimentSpec::parse(
            "a.toml",
            &MIN.replace("window = 2", "window = 2\nwidth = 3"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("width"), "{e}");
        let e = ExperimentSpec::parse("a.toml", &MIN.replace("trials = 3", "trials = 0"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml") && e.contains("`trials`"), "{e}");
        let dup = format!("{MIN}\n[[methods]]\nmethod = \"random\"\n");
        let e = ExperimentSpec::parse("a.toml", &dup)
            .unwrap_err()
            .to_string();
        assert!(e.contains("methods[1].label") && e.contains("twice"), "{e}");
        let e = ExperimentSpec::parse(
            "a.toml",
            &format!("{MIN}\n[check]\nbetter = \"random\"\nthan = \"lstd\"\n"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("check.than"), "{e}");
    }

    #[test]
    fn sizes_are_checked_against_the_limits_naming_the_field() {
        let e = ExperimentSpec::parse("a.toml", &MIN.replace("trials = 3", "trials = 100000000"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("a.toml") && e.contains("`trials`") && e.contains("100000"),
            "{e}"
        );
        let e = ExperimentSpec::parse(
            "a.toml",
            &MIN.replace("episodes = 5", "episodes = 1000000000"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("`episodes`") && e.contains("10000000"), "{e}");
        let e = ExperimentSpec::parse(
            "a.toml",
            &MIN.replace("trials = 3", "trials = 10000")
                .replace("episodes = 5", "episodes = 10000"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("`trials x episodes`") && e.contains("100000000 episode records"),
            "{e}"
        );
        let e = ExperimentSpec::parse(
            "a.toml",
            &format!("{MIN}\n[policy_map]\ngrid = [100000, 100000]\n"),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("policy_map.grid") && e.contains("2..=500"),
            "{e}"
        );
        let s = ExperimentSpec::parse("a.toml", MIN).unwrap();
        assert_eq!(
            s.checked_scale("a.toml", false, None, None).unwrap(),
            (3, 5)
        );
        let e = s
            .checked_scale("a.toml", false, None, Some(1_000_000_000))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.toml") && e.contains("`--episodes`"), "{e}");
        let e = s
            .checked_scale("a.toml", true, Some(200_000), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`--trials`"), "{e}");
    }

    #[test]
    fn unknown_id_suggests_the_closest() {
        let e = shipped_spec("fig4-pudle").unwrap_err().to_string();
        assert!(e.contains("did you mean 'fig4-puddle'"), "{e}");
    }
}
