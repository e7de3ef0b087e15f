//! `REPORT.md`: per experiment, each method's final measure ± CI, the paper's
//! claim beside it and whether this run holds it, the plot, the settings used and
//! the run time. Written from the `summary.json` files, never from live agents.

use super::results::{Summary, Verdict};
use super::spec::ExperimentError;
use std::fmt::Write as _;
use std::path::Path;

/// One experiment's entry in the report: its summary, or the error that stopped it.
pub enum Entry {
    Done(Box<Summary>),
    Failed { id: String, error: String },
}

fn ci(c: Option<[f64; 2]>) -> String {
    c.map(|[lo, hi]| format!("[{lo:.3}, {hi:.3}]")).unwrap_or_else(|| "n/a (one trial)".into())
}

/// Renders the report (`out` is the results root the plots are relative to).
pub fn render(entries: &[Entry], total_wall_s: f64, quick: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# emrl: reproduction report\n");
    let _ = writeln!(
        s,
        "emrl {} — {} experiments, total run time {:.1} s{}.\n",
        env!("CARGO_PKG_VERSION"),
        entries.len(),
        total_wall_s,
        if quick { " (**--quick smoke scale: too few trials and episodes to test any claim**)" } else { "" }
    );
    let _ = writeln!(
        s,
        "Each check compares two methods' 95% Student-t confidence intervals over trials: \
         non-overlapping in the claimed direction → **holds**; overlapping → **not resolved**; \
         non-overlapping the other way → **does not hold**.\n"
    );
    let _ = writeln!(s, "| experiment | claim check | verdict |\n|---|---|---|");
    for e in entries {
        match e {
            Entry::Done(sm) => {
                let (c, v) = match &sm.check {
                    Some(c) => (format!("{} vs {}", c.better, c.than), c.verdict.text().to_string()),
                    None => ("—".into(), "—".into()),
                };
                let _ = writeln!(s, "| [{}](#{}) | {c} | {v} |", sm.experiment, sm.experiment);
            }
            Entry::Failed { id, .. } => {
                let _ = writeln!(s, "| {id} | — | **failed** |");
            }
        }
    }
    s.push('\n');
    for e in entries {
        match e {
            Entry::Failed { id, error } => {
                let _ = writeln!(s, "## {id}\n\n**The run failed:** {error}\n");
            }
            Entry::Done(sm) => section(&mut s, sm),
        }
    }
    s
}

fn section(s: &mut String, sm: &Summary) {
    let _ = writeln!(s, "## {}\n\n{}\n", sm.experiment, sm.title);
    if !sm.claim.is_empty() {
        let _ = writeln!(s, "**Paper's claim.** {}\n", sm.claim);
    }
    if let Some(c) = &sm.check {
        let word = match c.verdict {
            Verdict::Holds => "**holds**",
            Verdict::NotResolved => "**not resolved**",
            Verdict::DoesNotHold => "**does not hold**",
        };
        let _ = writeln!(s, "**Check:** {} better than {} — {word} in this run: {}.\n", c.better, c.than, c.explanation);
    }
    let _ = writeln!(
        s,
        "| method | final {} (mean) | 95% CI | mean over episodes | 95% CI | basis size | terminated | steps (last) | wall s |",
        sm.measure.label()
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    for l in &sm.method_order {
        if let Some(m) = sm.methods.get(l) {
            let _ = writeln!(
                s,
                "| {l} ({}) | {:.3} | {} | {:.3} | {} | {:.1} | {:.0}% | {:.1} | {:.1} |",
                m.method,
                m.final_mean,
                ci(m.final_ci95),
                m.mean_over_episodes,
                ci(m.mean_over_episodes_ci95),
                m.mean_basis_size,
                100.0 * m.terminated_fraction,
                m.mean_steps_last,
                m.wall_s
            );
        }
    }
    let _ = writeln!(s, "\n![{0}]({0}/curve.png)\n", sm.experiment);
    for l in &sm.method_order {
        let p = format!("{}/policy-{l}.png", sm.experiment);
        if sm.methods.contains_key(l) && sm.experiment.starts_with("fig") && sm.domain.get("env").and_then(|v| v.as_str()) == Some("robot-nav") {
            let _ = writeln!(s, "![policy {l}]({p})\n");
        }
    }
    let _ = writeln!(
        s,
        "Settings: {} trials × {} episodes, seed {}{}, run time {:.1} s. Domain: `{}`{}.\n",
        sm.trials,
        sm.episodes,
        sm.seed,
        if sm.quick { " (--quick)" } else { "" },
        sm.wall_s,
        serde_json::to_string(&sm.domain).unwrap_or_default(),
        sm.policy.as_ref().map(|p| format!(", policy `{p}`")).unwrap_or_default()
    );
    for l in &sm.method_order {
        if let Some(m) = sm.methods.get(l) {
            let _ = writeln!(s, "- `{l}`: `{}` with `{}`", m.method, serde_json::to_string(&m.params).unwrap_or_default());
        }
    }
    if !sm.notes.is_empty() {
        let _ = writeln!(s, "\nSettings the paper does not give, and what this file chose:\n");
        for n in &sm.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s.push('\n');
}

/// Writes `REPORT.md` to `path`.
pub fn write(path: &Path, entries: &[Entry], total_wall_s: f64, quick: bool) -> Result<(), ExperimentError> {
    std::fs::write(path, render(entries, total_wall_s, quick)).map_err(|e| ExperimentError::io(path, e))
}
