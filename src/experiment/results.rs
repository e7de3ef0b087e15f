//! Results: the per-episode records, their CSV files, learning curves and the summary.
//!
//! `episodes.csv` holds one row per (method, trial, episode); everything else —
//! the curves, `summary.json`, the plots and the report — is computed from it, so
//! results can be re-plotted without re-running. Confidence intervals are 95%
//! Student-t intervals over trials: `mean ± t(0.975, n−1) · sd / √n`, with `t`
//! from a table for n−1 ≤ 30 and the Cornish–Fisher expansion beyond (error < 1e-4).

use super::spec::{CheckOn, ClaimCheck, ExperimentError, Measure};
use crate::env::Goal;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One episode of one trial of one method: a row of `episodes.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct EpisodeRecord {
    /// The method's label in the experiment.
    pub method: String,
    /// Trial index, from 0.
    pub trial: usize,
    /// Episode number, from 1.
    pub episode: usize,
    /// Undiscounted return.
    #[serde(rename = "return")]
    pub ret: f64,
    pub steps: usize,
    /// Whether the episode ended by a true termination (goal or crash), not the time limit.
    pub terminated: bool,
    /// Clusters or features in use after the episode.
    pub basis_size: usize,
    /// RMSE of V after the episode, where the experiment measures it.
    pub rmse: Option<f64>,
    /// Online-EM's lock-in diagnostics after the episode: the 10th / 90th
    /// percentiles of the cluster values, and the share of greedy choices that
    /// took an unknown action (optimistic readout). Empty for other methods.
    pub value_p10: Option<f64>,
    pub value_p90: Option<f64>,
    pub unknown_share: Option<f64>,
    /// Wall time of the episode in seconds (the last column: the only one that
    /// differs between runs).
    pub wall_s: f64,
}

/// Writes records as CSV to `path` via a temporary file and a rename.
pub fn write_records(path: &Path, records: &[EpisodeRecord]) -> Result<(), ExperimentError> {
    super::files::replace_with(path, |file| {
        let mut w = csv::Writer::from_writer(file);
        for r in records {
            w.serialize(r).map_err(|e| csv_err(path, e))?;
        }
        w.flush().map_err(|e| ExperimentError::io(path, e))
    })
}

/// Records as the bytes of their CSV file (`path` names it in errors).
pub fn records_bytes(path: &Path, records: &[EpisodeRecord]) -> Result<Vec<u8>, ExperimentError> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in records {
        w.serialize(r).map_err(|e| csv_err(path, e))?;
    }
    w.into_inner()
        .map_err(|e| ExperimentError::csv_into_inner(path, e))
}

/// Reads records written by [`write_records`].
pub fn read_records(path: &Path) -> Result<Vec<EpisodeRecord>, ExperimentError> {
    let file = crate::input::open_regular(path).map_err(|e| ExperimentError::read(path, e))?;
    let mut r = csv::Reader::from_reader(file);
    r.deserialize()
        .collect::<Result<Vec<EpisodeRecord>, _>>()
        .map_err(|e| csv_err(path, e))
}

fn csv_err(path: &Path, e: csv::Error) -> ExperimentError {
    ExperimentError::csv(path, e)
}

/// The measure of one trial per episode (its records sorted by episode).
pub fn trial_curve(records: &[EpisodeRecord], measure: &Measure) -> Vec<f64> {
    match measure {
        Measure::Return { window } => {
            let mut out = Vec::with_capacity(records.len());
            let mut sum = 0.0;
            for (i, r) in records.iter().enumerate() {
                sum += r.ret;
                if i >= *window {
                    sum -= records[i - window].ret;
                }
                out.push(sum / (i + 1).min(*window) as f64);
            }
            out
        }
        Measure::Rmse => records.iter().map(|r| r.rmse.unwrap_or(f64::NAN)).collect(),
    }
}

/// `t(0.975, df)`, the two-sided 95% Student-t quantile.
pub fn t975(df: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281, 2.2010,
        2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860, 2.0796, 2.0739,
        2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423,
    ];
    assert!(df >= 1, "t975: df must be >= 1");
    if df <= 30 {
        return TABLE[df - 1];
    }
    // Cornish–Fisher expansion of the t quantile around the normal's z.
    let z: f64 = 1.959_963_984_540_054;
    let n = df as f64;
    let g1 = (z.powi(3) + z) / 4.0;
    let g2 = (5.0 * z.powi(5) + 16.0 * z.powi(3) + 3.0 * z) / 96.0;
    let g3 = (3.0 * z.powi(7) + 19.0 * z.powi(5) + 17.0 * z.powi(3) - 15.0 * z) / 384.0;
    z + g1 / n + g2 / (n * n) + g3 / (n * n * n)
}

/// Mean, sample standard deviation and 95% CI of finite values (the CI is `None` for fewer than 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    pub mean: f64,
    pub sd: Option<f64>,
    pub ci95: Option<[f64; 2]>,
    pub n: usize,
}

pub fn stat(values: &[f64]) -> Stat {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    let n = v.len();
    if n == 0 {
        return Stat {
            mean: f64::NAN,
            sd: None,
            ci95: None,
            n,
        };
    }
    let mean = v.iter().sum::<f64>() / n as f64;
    if n < 2 {
        return Stat {
            mean,
            sd: None,
            ci95: None,
            n,
        };
    }
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
    let half = t975(n - 1) * sd / (n as f64).sqrt();
    Stat {
        mean,
        sd: Some(sd),
        ci95: Some([mean - half, mean + half]),
        n,
    }
}

/// Per-method learning curves: mean and 95% band over trials, per episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub label: String,
    pub mean: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
}

/// Records grouped as `label -> trial -> records sorted by episode`, in `order`.
pub fn group(
    records: &[EpisodeRecord],
    order: &[String],
) -> Vec<(String, Vec<Vec<EpisodeRecord>>)> {
    let mut by: BTreeMap<&str, BTreeMap<usize, Vec<EpisodeRecord>>> = BTreeMap::new();
    for r in records {
        by.entry(&r.method)
            .or_default()
            .entry(r.trial)
            .or_default()
            .push(r.clone());
    }
    let mut labels: Vec<String> = order
        .iter()
        .filter(|l| by.contains_key(l.as_str()))
        .cloned()
        .collect();
    for l in by.keys() {
        if !labels.iter().any(|x| x == l) {
            labels.push(l.to_string());
        }
    }
    labels
        .into_iter()
        .map(|l| {
            let trials = by.remove(l.as_str()).unwrap_or_default();
            let trials = trials
                .into_values()
                .map(|mut v| {
                    v.sort_by_key(|r| r.episode);
                    v
                })
                .collect();
            (l, trials)
        })
        .collect()
}

/// The curves of every method (labels in `order` first).
pub fn curves(records: &[EpisodeRecord], order: &[String], measure: &Measure) -> Vec<Curve> {
    group(records, order)
        .into_iter()
        .map(|(label, trials)| {
            let per_trial: Vec<Vec<f64>> = trials.iter().map(|t| trial_curve(t, measure)).collect();
            let len = per_trial.iter().map(|c| c.len()).max().unwrap_or(0);
            let (mut mean, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
            for e in 0..len {
                let vals: Vec<f64> = per_trial.iter().filter_map(|c| c.get(e).copied()).collect();
                let s = stat(&vals);
                mean.push(s.mean);
                let [l, h] = s.ci95.unwrap_or([s.mean, s.mean]);
                lo.push(l);
                hi.push(h);
            }
            Curve {
                label,
                mean,
                lo,
                hi,
            }
        })
        .collect()
}

/// Writes `curve.csv`: `method,episode,mean,ci95_lo,ci95_hi` (via a temporary file and a rename).
pub fn write_curves(path: &Path, curves: &[Curve]) -> Result<(), ExperimentError> {
    super::files::replace_with(path, |file| write_curves_to(path, file, curves))
}

fn write_curves_to(
    path: &Path,
    file: &mut std::fs::File,
    curves: &[Curve],
) -> Result<(), ExperimentError> {
    let mut w = csv::Writer::from_writer(file);
    w.write_record(["method", "episode", "mean", "ci95_lo", "ci95_hi"])
        .map_err(|e| csv_err(path, e))?;
    for c in curves {
        for e in 0..c.mean.len() {
            w.write_record([
                c.label.clone(),
                (e + 1).to_string(),
                c.mean[e].to_string(),
                c.lo[e].to_string(),
                c.hi[e].to_string(),
            ])
            .map_err(|e| csv_err(path, e))?;
        }
    }
    w.flush().map_err(|e| ExperimentError::io(path, e))
}

/// One method's entry in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodSummary {
    pub method: String,
    pub params: serde_json::Value,
    pub trials: usize,
    /// The measure at the last episode, averaged over trials.
    pub final_mean: f64,
    pub final_ci95: Option<[f64; 2]>,
    pub final_sd: Option<f64>,
    /// The measure averaged over all episodes (area under the curve), over trials.
    pub mean_over_episodes: f64,
    pub mean_over_episodes_ci95: Option<[f64; 2]>,
    /// Clusters or features in use at the last episode, averaged over trials.
    pub mean_basis_size: f64,
    /// Fraction of all episodes that ended by termination (goal or crash).
    pub terminated_fraction: f64,
    /// Mean steps per episode over the last `window` (or 10) episodes.
    pub mean_steps_last: f64,
    /// Total wall time of the method's trials (summed over trials).
    pub wall_s: f64,
    /// Steps of all the method's trials (with `wall_s`, the time per step).
    #[serde(default)]
    pub total_steps: u64,
    /// The median over trials of the final measure (a mean hides a bimodal result).
    #[serde(default)]
    pub final_median: f64,
    /// Trials stuck at the end: fewer than half of their last `window` episodes
    /// (10 for RMSE) ended by termination, or on a domain where the task is to last,
    /// ran to the time limit ([`is_stuck`]).
    #[serde(default)]
    pub stuck_trials: usize,
    /// The final measure of each trial, in trial order (for paired differences).
    #[serde(default)]
    pub trial_finals: Vec<f64>,
}

/// Whether a trial is stuck: fewer than half of its last `window` episodes did what
/// the domain's episodes are for ([`Goal`]) — on a domain with a goal, ended by
/// termination (the goal, or a crash) rather than running into the time limit; on a
/// domain where the task is to last (cart-pole), ran to the time limit rather than
/// terminating.
pub fn is_stuck(records: &[EpisodeRecord], window: usize, goal: Goal) -> bool {
    let tail = &records[records.len().saturating_sub(window.max(1))..];
    let done = |r: &&EpisodeRecord| match goal {
        Goal::Reach => r.terminated,
        Goal::Survive => !r.terminated,
    };
    2 * tail.iter().filter(done).count() < tail.len()
}

/// The median of finite values (NaN when there are none).
pub fn median(values: &[f64]) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The paired difference `better − than` of the trials' final measures (common
/// random numbers: trial t of both methods met the same starts and noise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PairedDiff {
    pub mean: f64,
    pub ci95: Option<[f64; 2]>,
    pub n: usize,
}

/// Paired difference of two methods' per-trial finals (over the trials both have).
pub fn paired_diff(a: &MethodSummary, b: &MethodSummary) -> Option<PairedDiff> {
    let d: Vec<f64> = a
        .trial_finals
        .iter()
        .zip(&b.trial_finals)
        .map(|(x, y)| x - y)
        .collect();
    if d.is_empty() {
        return None;
    }
    let st = stat(&d);
    Some(PairedDiff {
        mean: st.mean,
        ci95: st.ci95,
        n: st.n,
    })
}

impl MethodSummary {
    /// The statistic a check compares.
    pub fn on(&self, on: CheckOn) -> (f64, Option<[f64; 2]>) {
        match on {
            CheckOn::Final => (self.final_mean, self.final_ci95),
            CheckOn::Mean => (self.mean_over_episodes, self.mean_over_episodes_ci95),
        }
    }
}

/// The verdict of a claim check.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    Holds,
    NotResolved,
    DoesNotHold,
}

impl Verdict {
    pub fn text(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::NotResolved => "not resolved",
            Verdict::DoesNotHold => "does not hold",
        }
    }
}

/// The check and its outcome, as recorded in the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckResult {
    pub better: String,
    pub than: String,
    pub on: CheckOn,
    pub verdict: Verdict,
    pub explanation: String,
    /// The same comparison on the other statistic (final ↔ mean over episodes), for the record.
    #[serde(default)]
    pub other: Option<(CheckOn, Verdict)>,
    /// The paired difference `better − than` of the final measure, trial by trial.
    #[serde(default)]
    pub paired_final: Option<PairedDiff>,
}

/// Compares two methods' statistics with their CIs (see [`super::spec::ClaimCheck`]).
pub fn check_claim(
    check: &ClaimCheck,
    methods: &BTreeMap<String, MethodSummary>,
    measure: &Measure,
) -> Option<CheckResult> {
    let mut r = check_on(check, methods, measure)?;
    let other_on = match check.on {
        CheckOn::Final => CheckOn::Mean,
        CheckOn::Mean => CheckOn::Final,
    };
    let o = check_on(
        &ClaimCheck {
            on: other_on,
            ..check.clone()
        },
        methods,
        measure,
    )?;
    r.other = Some((other_on, o.verdict));
    r.paired_final = paired_diff(methods.get(&check.better)?, methods.get(&check.than)?);
    Some(r)
}

fn check_on(
    check: &ClaimCheck,
    methods: &BTreeMap<String, MethodSummary>,
    measure: &Measure,
) -> Option<CheckResult> {
    let a = methods.get(&check.better)?;
    let b = methods.get(&check.than)?;
    let ((ma, ca), (mb, cb)) = (a.on(check.on), b.on(check.on));
    let hib = measure.higher_is_better();
    // Without a CI on both sides (fewer than 2 trials, or fewer than 2 finite values)
    // nothing is resolved: a zero-width interval would "hold" on one trial (#26).
    let no_ci = ca.is_none() || cb.is_none();
    let (ca, cb) = (ca.unwrap_or([ma, ma]), cb.unwrap_or([mb, mb]));
    let a_better_sep = if hib { ca[0] > cb[1] } else { ca[1] < cb[0] };
    let b_better_sep = if hib { cb[0] > ca[1] } else { cb[1] < ca[0] };
    let verdict = if no_ci {
        Verdict::NotResolved
    } else if a_better_sep {
        Verdict::Holds
    } else if b_better_sep {
        Verdict::DoesNotHold
    } else {
        Verdict::NotResolved
    };
    let what = match check.on {
        CheckOn::Final => "final",
        CheckOn::Mean => "mean over episodes",
    };
    let dir = if hib { "higher" } else { "lower" };
    let explanation = format!(
        "{what} {}: {} {:.4} [{:.4}, {:.4}] vs {} {:.4} [{:.4}, {:.4}] ({dir} is better; {})",
        measure.label(),
        check.better,
        ma,
        ca[0],
        ca[1],
        check.than,
        mb,
        cb[0],
        cb[1],
        match verdict {
            _ if no_ci => "fewer than 2 trials give no CI: not resolved",
            Verdict::Holds => "CIs do not overlap, in the claimed direction",
            Verdict::NotResolved => "CIs overlap",
            Verdict::DoesNotHold => "CIs do not overlap, against the claim",
        }
    );
    Some(CheckResult {
        better: check.better.clone(),
        than: check.than.clone(),
        on: check.on,
        verdict,
        explanation,
        other: None,
        paired_final: None,
    })
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct Summary {
    pub experiment: String,
    pub title: String,
    pub claim: String,
    pub notes: Vec<String>,
    pub measure: Measure,
    pub trials: usize,
    pub episodes: usize,
    pub seed: u64,
    pub quick: bool,
    pub version: String,
    pub domain: serde_json::Value,
    pub policy: Option<String>,
    /// Method labels in the file's order.
    pub method_order: Vec<String>,
    pub methods: BTreeMap<String, MethodSummary>,
    pub check: Option<CheckResult>,
    /// Wall time of the whole run.
    pub wall_s: f64,
    /// The experiment file, when the experiment's id is a shipped experiment's but
    /// its settings differ from it (`emrl run` of a file of one's own): REPORT.md
    /// marks the result as not the shipped experiment's. Absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_shipped_from: Option<String>,
}

impl Summary {
    /// The mark of a result whose id is a shipped experiment's but whose settings
    /// differ ([`Summary::not_shipped_from`]): `(from x.toml — not the shipped
    /// experiment fig4-puddle: settings differ)`.
    pub fn not_shipped_note(&self) -> Option<String> {
        self.not_shipped_from.as_ref().map(|file| {
            format!(
                "(from {} — not the shipped experiment {}: settings differ)",
                file.escape_debug(),
                self.experiment
            )
        })
    }

    pub fn write(&self, path: &Path) -> Result<(), ExperimentError> {
        let text =
            serde_json::to_string_pretty(self).map_err(|e| ExperimentError::json(path, e))?;
        super::files::replace(path, (text + "\n").as_bytes())
    }
    pub fn read(path: &Path) -> Result<Self, ExperimentError> {
        let text = crate::input::read_to_string(path).map_err(|e| ExperimentError::io(path, e))?;
        serde_json::from_str(&text).map_err(|e| ExperimentError::json(path, e))
    }
}

/// Summarises one method's trials (each sorted by episode).
pub fn summarise_method(
    method: &str,
    params: serde_json::Value,
    trials: &[Vec<EpisodeRecord>],
    measure: &Measure,
    goal: Goal,
) -> MethodSummary {
    let curves: Vec<Vec<f64>> = trials.iter().map(|t| trial_curve(t, measure)).collect();
    let finals: Vec<f64> = curves.iter().filter_map(|c| c.last().copied()).collect();
    let means: Vec<f64> = curves
        .iter()
        .map(|c| c.iter().sum::<f64>() / c.len().max(1) as f64)
        .collect();
    let basis: Vec<f64> = trials
        .iter()
        .filter_map(|t| t.last().map(|r| r.basis_size as f64))
        .collect();
    let last_n = match measure {
        Measure::Return { window } => *window,
        Measure::Rmse => 10,
    };
    let steps: Vec<f64> = trials
        .iter()
        .map(|t| {
            let tail = &t[t.len().saturating_sub(last_n)..];
            tail.iter().map(|r| r.steps as f64).sum::<f64>() / tail.len().max(1) as f64
        })
        .collect();
    let all: usize = trials.iter().map(|t| t.len()).sum();
    let term: usize = trials
        .iter()
        .map(|t| t.iter().filter(|r| r.terminated).count())
        .sum();
    let fs = stat(&finals);
    let ms = stat(&means);
    MethodSummary {
        method: method.to_string(),
        params,
        trials: trials.len(),
        final_mean: fs.mean,
        final_ci95: fs.ci95,
        final_sd: fs.sd,
        mean_over_episodes: ms.mean,
        mean_over_episodes_ci95: ms.ci95,
        mean_basis_size: stat(&basis).mean,
        terminated_fraction: term as f64 / all.max(1) as f64,
        mean_steps_last: stat(&steps).mean,
        wall_s: trials.iter().flat_map(|t| t.iter().map(|r| r.wall_s)).sum(),
        total_steps: trials
            .iter()
            .flat_map(|t| t.iter().map(|r| r.steps as u64))
            .sum(),
        final_median: median(&finals),
        stuck_trials: trials.iter().filter(|t| is_stuck(t, last_n, goal)).count(),
        trial_finals: finals,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(trial: usize, episode: usize, ret: f64) -> EpisodeRecord {
        EpisodeRecord {
            method: "m".into(),
            trial,
            episode,
            ret,
            steps: 1,
            terminated: true,
            basis_size: 3,
            rmse: None,
            wall_s: 0.0,
            value_p10: None,
            value_p90: None,
            unknown_share: None,
        }
    }

    #[test]
    fn windowed_return_is_the_mean_of_the_last_episodes() {
        let r: Vec<_> = [1.0, 2.0, 3.0, 4.0, 5.0]
            .iter()
            .enumerate()
            .map(|(i, x)| rec(0, i + 1, *x))
            .collect();
        assert_eq!(
            trial_curve(&r, &Measure::Return { window: 2 }),
            vec![1.0, 1.5, 2.5, 3.5, 4.5]
        );
        assert_eq!(
            trial_curve(&r, &Measure::Return { window: 100 }),
            vec![1.0, 1.5, 2.0, 2.5, 3.0]
        );
    }

    #[test]
    fn t_quantiles_match_known_values() {
        assert!((t975(1) - 12.7062).abs() < 1e-4);
        assert!((t975(29) - 2.0452).abs() < 1e-4);
        // Reference values of t(0.975, df) for df = 40, 60, 120.
        assert!((t975(40) - 2.02108).abs() < 2e-4, "{}", t975(40));
        assert!((t975(60) - 2.00030).abs() < 2e-4, "{}", t975(60));
        assert!((t975(120) - 1.97993).abs() < 1e-4, "{}", t975(120));
    }

    #[test]
    fn stat_gives_the_t_interval() {
        let s = stat(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        let sd = (5.0f64 / 3.0).sqrt();
        assert!((s.sd.unwrap() - sd).abs() < 1e-12);
        let half = 3.1824 * sd / 2.0;
        assert!((s.ci95.unwrap()[0] - (2.5 - half)).abs() < 1e-12);
        assert_eq!(stat(&[1.0]).ci95, None);
    }

    #[test]
    fn claim_check_reads_the_direction_of_the_measure() {
        let mk = |m: f64, lo: f64, hi: f64| MethodSummary {
            method: "x".into(),
            params: serde_json::Value::Null,
            trials: 30,
            final_mean: m,
            final_ci95: Some([lo, hi]),
            final_sd: None,
            mean_over_episodes: m,
            mean_over_episodes_ci95: Some([lo, hi]),
            mean_basis_size: 0.0,
            terminated_fraction: 1.0,
            mean_steps_last: 1.0,
            wall_s: 0.0,
            total_steps: 30,
            final_median: m,
            stuck_trials: 0,
            trial_finals: vec![m],
        };
        let mut ms = BTreeMap::new();
        ms.insert("a".to_string(), mk(-10.0, -12.0, -8.0));
        ms.insert("b".to_string(), mk(-20.0, -22.0, -18.0));
        let c = ClaimCheck {
            better: "a".into(),
            than: "b".into(),
            on: CheckOn::Final,
        };
        let ret = Measure::Return { window: 30 };
        let r = check_claim(&c, &ms, &ret).unwrap();
        assert_eq!(r.verdict, Verdict::Holds);
        assert_eq!(r.other, Some((CheckOn::Mean, Verdict::Holds)));
        assert_eq!(
            check_claim(&c, &ms, &Measure::Rmse).unwrap().verdict,
            Verdict::DoesNotHold
        );
        ms.insert("b".to_string(), mk(-11.0, -13.0, -9.0));
        assert_eq!(
            check_claim(&c, &ms, &ret).unwrap().verdict,
            Verdict::NotResolved
        );
    }

    #[test]
    fn records_round_trip_through_csv_with_empty_rmse() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.csv");
        let mut r = vec![rec(0, 1, -3.5), rec(0, 2, -1.0)];
        r[1].rmse = Some(0.25);
        write_records(&p, &r).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(
            text.starts_with(
                "method,trial,episode,return,steps,terminated,basis_size,rmse,value_p10,value_p90,unknown_share,wall_s\n"
            ),
            "{text}"
        );
        assert!(text.contains("m,0,1,-3.5,1,true,3,,,,,0.0"), "{text}");
        assert_eq!(read_records(&p).unwrap(), r);
    }

    /// A trial is stuck when fewer than half of its last `window` episodes ended by
    /// termination: a learner that reaches the goal early and then only runs into the
    /// time limit is stuck; one that reaches it in exactly half is not.
    #[test]
    fn stuck_means_fewer_than_half_of_the_last_window_terminated() {
        let trial = |ends: &[bool]| -> Vec<EpisodeRecord> {
            ends.iter()
                .enumerate()
                .map(|(i, &t)| EpisodeRecord {
                    terminated: t,
                    ..rec(0, i + 1, if t { -100.0 } else { -1000.0 })
                })
                .collect()
        };
        // learned early, then locked in: the last 4 of 4 hit the time limit
        let locked = trial(&[true, true, true, true, false, false, false, false]);
        assert!(is_stuck(&locked, 4, Goal::Reach));
        // the whole run counts: 4 of 8 terminated is not fewer than half
        assert!(!is_stuck(&locked, 8, Goal::Reach));
        // exactly half of the window terminated: not stuck; one fewer: stuck
        let half = trial(&[false, false, true, false, true, false]);
        assert!(!is_stuck(&half, 4, Goal::Reach));
        assert!(is_stuck(&half, 6, Goal::Reach));
        // a window longer than the trial looks at every episode
        assert!(!is_stuck(&trial(&[true, false]), 30, Goal::Reach));
        assert!(is_stuck(&trial(&[false, false, true]), 30, Goal::Reach));
        // where the task is to last (cart-pole), terminating is the failure
        assert!(!is_stuck(&locked, 4, Goal::Survive));
        assert!(is_stuck(&trial(&[false, true, true]), 30, Goal::Survive));
        assert!(!is_stuck(&half, 6, Goal::Survive));
    }
}
