//! `REPORT.md`: per experiment, each method's final measure ± CI, the paper's
//! claim beside it and whether this run holds it, the plot, the settings used and
//! the run time. Written from the `summary.json` files, never from live agents.
//!
//! Where an experiment with a claim check also ran `sarsa-lambda` (the canonical
//! baseline, not in the paper), a second line compares the check's `better` method with
//! it by the same rule and on the same statistic ([`baseline_check`]).
//!
//! Where an experiment ran `cluster-rmax` (the planner, beyond the paper), further lines
//! check it against Sarsa(λ) and against the online-EM default on the mean over
//! episodes, the sample efficiency it is built for ([`planner_checks`]).

use super::results::{check_claim, CheckResult, MethodSummary, Summary, Verdict};
use super::spec::ExperimentError;
use super::spec::{CheckOn, ClaimCheck};
use std::fmt::Write as _;
use std::path::Path;

/// One experiment's entry in the report: its summary, or the error that stopped it.
pub enum Entry {
    Done(Box<Summary>),
    Failed {
        id: String,
        error: String,
    },
    /// Not run yet (an interrupted or running `reproduce all`).
    Pending {
        id: String,
    },
}

impl Entry {
    pub fn clone_entry(&self) -> Entry {
        match self {
            Entry::Done(s) => Entry::Done(s.clone()),
            Entry::Failed { id, error } => Entry::Failed {
                id: id.clone(),
                error: error.clone(),
            },
            Entry::Pending { id } => Entry::Pending { id: id.clone() },
        }
    }
}

/// The method compared with the claim's `better` method on a second line.
pub const BASELINE_METHOD: &str = "sarsa-lambda";

/// The claim check's `better` method against the first method labelled with
/// [`BASELINE_METHOD`] (same statistic, same verdict rule), when the summary has both.
pub fn baseline_check(sm: &Summary) -> Option<CheckResult> {
    let c = sm.check.as_ref()?;
    let label = sm.method_order.iter().find(|l| {
        sm.methods
            .get(*l)
            .is_some_and(|m| m.method == BASELINE_METHOD)
    })?;
    if *label == c.better {
        return None;
    }
    check_claim(
        &ClaimCheck {
            better: c.better.clone(),
            than: label.clone(),
            on: c.on,
        },
        &sm.methods,
        &sm.measure,
    )
}

/// The method whose checks [`planner_checks`] adds.
pub const PLANNER_METHOD: &str = "cluster-rmax";

/// The first method labelled with `method`, preferring the label equal to its name.
fn label_of<'a>(sm: &'a Summary, method: &str) -> Option<&'a String> {
    let of = |l: &&String| sm.methods.get(*l).is_some_and(|m| m.method == method);
    sm.method_order
        .iter()
        .find(|l| of(l) && l.as_str() == method)
        .or_else(|| sm.method_order.iter().find(of))
}

/// `cluster-rmax` better than `sarsa-lambda`, and better than `online-em`, on the mean
/// over episodes (the final value on the second statistic), for each of the two the
/// summary ran; empty without a `cluster-rmax` method.
pub fn planner_checks(sm: &Summary) -> Vec<CheckResult> {
    let Some(planner) = label_of(sm, PLANNER_METHOD) else {
        return Vec::new();
    };
    [BASELINE_METHOD, "online-em"]
        .iter()
        .filter_map(|m| label_of(sm, m))
        .filter_map(|than| {
            check_claim(
                &ClaimCheck {
                    better: planner.clone(),
                    than: than.clone(),
                    on: CheckOn::Mean,
                },
                &sm.methods,
                &sm.measure,
            )
        })
        .collect()
}

fn on_text(o: CheckOn) -> &'static str {
    if o == CheckOn::Final {
        "final"
    } else {
        "mean over episodes"
    }
}

/// `verdict (statistic) (other statistic: verdict)`, the report's verdict cell.
fn verdict_cell(c: &CheckResult) -> String {
    let other = c
        .other
        .map(|(o, v)| format!(" ({}: {})", on_text(o), v.text()))
        .unwrap_or_default();
    format!("{} ({}){other}", c.verdict.text(), on_text(c.on))
}

/// The method's wall time per step, µs (summed over trials; "—" for summaries of
/// versions that did not count the steps).
fn per_step(m: &MethodSummary) -> String {
    if m.total_steps == 0 {
        return "—".into();
    }
    format!("{:.1}", 1e6 * m.wall_s / m.total_steps as f64)
}

fn ci(c: Option<[f64; 2]>) -> String {
    c.map(|[lo, hi]| format!("[{lo:.3}, {hi:.3}]"))
        .unwrap_or_else(|| "n/a (one trial)".into())
}

/// Renders the report (`out` is the results root the plots are relative to).
/// `out` is the results root (plots are linked relative to it and only when they exist).
pub fn render(out: &Path, entries: &[Entry], total_wall_s: f64, quick: bool) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# emrl: reproduction report\n");
    let _ = writeln!(
        s,
        "emrl {} — {} experiments ({} finished), total run time {:.1} s{}.\n",
        env!("CARGO_PKG_VERSION"),
        entries.len(),
        entries
            .iter()
            .filter(|e| matches!(e, Entry::Done(_)))
            .count(),
        total_wall_s,
        if quick {
            " (**--quick smoke scale: too few trials and episodes to test any claim**)"
        } else {
            ""
        }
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
                    Some(c) => (format!("{} vs {}", c.better, c.than), verdict_cell(c)),
                    None => ("—".into(), "—".into()),
                };
                let mark = sm
                    .not_shipped_note()
                    .map(|n| format!(" {}", n.replace('|', "\\|")))
                    .unwrap_or_default();
                let _ = writeln!(
                    s,
                    "| [{}](#{}){mark} | {c} | {v} |",
                    sm.experiment, sm.experiment
                );
                // A line that repeats the claim check (same two methods) is left out.
                let repeats = |better: &str, than: &str| {
                    sm.check
                        .as_ref()
                        .is_some_and(|c| c.better == better && c.than == than)
                };
                if let Some(b) = baseline_check(sm).filter(|b| !repeats(&b.better, &b.than)) {
                    let _ = writeln!(
                        s,
                        "| ↳ beside Sarsa(λ) | {} vs {} | {} |",
                        b.better,
                        b.than,
                        verdict_cell(&b)
                    );
                }
                for p in planner_checks(sm)
                    .into_iter()
                    .filter(|p| !repeats(&p.better, &p.than))
                {
                    let _ = writeln!(
                        s,
                        "| ↳ the planner | {} vs {} | {} |",
                        p.better,
                        p.than,
                        verdict_cell(&p)
                    );
                }
            }
            Entry::Failed { id, .. } => {
                let _ = writeln!(s, "| {id} | — | **failed** |");
            }
            Entry::Pending { id } => {
                let _ = writeln!(s, "| {id} | — | not run yet |");
            }
        }
    }
    s.push('\n');
    for e in entries {
        match e {
            Entry::Failed { id, error } => {
                let _ = writeln!(s, "## {id}\n\n**The run failed:** {error}\n");
            }
            Entry::Done(sm) => section(&mut s, sm, out),
            Entry::Pending { .. } => {}
        }
    }
    s
}

fn section(s: &mut String, sm: &Summary, out: &Path) {
    let _ = writeln!(s, "## {}\n\n{}\n", sm.experiment, sm.title);
    if let Some(file) = &sm.not_shipped_from {
        let _ = writeln!(
            s,
            "**Not the shipped experiment {id}.** This result comes from {}, whose id is \
             `{id}` but whose settings differ from `experiments/{id}.toml`: it is not a \
             reproduction of the shipped experiment.\n",
            file.escape_debug(),
            id = sm.experiment
        );
    }
    if !sm.claim.is_empty() {
        // The figures' claims are the paper's; the experiments beyond it state their own.
        let whose = if sm.experiment.starts_with("beyond-") {
            "Claim (beyond the paper)"
        } else {
            "Paper's claim"
        };
        let _ = writeln!(s, "**{whose}.** {}\n", sm.claim);
    }
    if let Some(c) = &sm.check {
        let word = match c.verdict {
            Verdict::Holds => "**holds**",
            Verdict::NotResolved => "**not resolved**",
            Verdict::DoesNotHold => "**does not hold**",
        };
        let other = match c.other {
            Some((CheckOn::Final, v)) => format!(" On the final value instead: {}.", v.text()),
            Some((CheckOn::Mean, v)) => {
                format!(" On the mean over episodes instead: {}.", v.text())
            }
            None => String::new(),
        };
        let paired = c
            .paired_final
            .map(|p| {
                format!(
                    " Paired over {} trials (same seeds), final {} − {}: {:+.3} {}.",
                    p.n,
                    c.better,
                    c.than,
                    p.mean,
                    ci(p.ci95)
                )
            })
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "**Check:** {} better than {} — {word} in this run: {}.{other}{paired}\n",
            c.better, c.than, c.explanation
        );
    }
    // A line that repeats the claim check (same two methods) is left out.
    let repeats = |better: &str, than: &str| {
        sm.check
            .as_ref()
            .is_some_and(|c| c.better == better && c.than == than)
    };
    if let Some(b) = baseline_check(sm).filter(|b| !repeats(&b.better, &b.than)) {
        let other = match b.other {
            Some((CheckOn::Final, v)) => format!(" On the final value instead: {}.", v.text()),
            Some((CheckOn::Mean, v)) => {
                format!(" On the mean over episodes instead: {}.", v.text())
            }
            None => String::new(),
        };
        let _ = writeln!(
            s,
            "**Beside Sarsa(λ)** (the canonical baseline, not in the paper): {} better than {} — \
             **{}** in this run: {}.{other}\n",
            b.better,
            b.than,
            b.verdict.text(),
            b.explanation
        );
    }
    for p in planner_checks(sm)
        .into_iter()
        .filter(|p| !repeats(&p.better, &p.than))
    {
        let other = match p.other {
            Some((o, v)) => format!(" On the {} instead: {}.", on_text(o), v.text()),
            None => String::new(),
        };
        let paired = p
            .paired_final
            .map(|d| {
                format!(
                    " Paired over {} trials (same seeds), final {} − {}: {:+.3} {}.",
                    d.n,
                    p.better,
                    p.than,
                    d.mean,
                    ci(d.ci95)
                )
            })
            .unwrap_or_default();
        let _ = writeln!(
            s,
            "**The planner** (beyond the paper): {} better than {} — **{}** in this run: {}.{other}{paired}\n",
            p.better,
            p.than,
            p.verdict.text(),
            p.explanation
        );
    }
    let _ = writeln!(
        s,
        "| method | final {} (mean) | 95% CI | median | stuck trials | mean over episodes | 95% CI | basis size | terminated | steps (last) | wall s | µs/step |",
        sm.measure.label()
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for l in &sm.method_order {
        if let Some(m) = sm.methods.get(l) {
            let _ = writeln!(
                s,
                "| {l} ({}) | {:.3} | {} | {:.3} | {}/{} | {:.3} | {} | {:.1} | {:.0}% | {:.1} | {:.1} | {} |",
                m.method,
                m.final_mean,
                ci(m.final_ci95),
                m.final_median,
                m.stuck_trials,
                m.trials,
                m.mean_over_episodes,
                ci(m.mean_over_episodes_ci95),
                m.mean_basis_size,
                100.0 * m.terminated_fraction,
                m.mean_steps_last,
                m.wall_s,
                per_step(m)
            );
        }
    }
    let _ = writeln!(s, "\n![{0}]({0}/curve.png)\n", sm.experiment);
    if sm.check.is_none() {
        if let Some((label, m)) = best(sm) {
            let _ = writeln!(
                s,
                "**Best:** `{label}` (mean over episodes of the measure {:.3}, final {:.3}); without a claim check, \
                 \"best\" is the highest mean over episodes, CIs in the table.\n",
                m.mean_over_episodes, m.final_mean
            );
        }
    }
    for l in &sm.method_order {
        let p = format!("{}/policy-{l}.png", sm.experiment);
        if out.join(&p).exists() {
            let _ = writeln!(
                s,
                "Greedy policy of `{l}` (trial 0):\n\n![policy {l}]({p})\n"
            );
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
        sm.policy
            .as_ref()
            .map(|p| format!(", policy `{p}`"))
            .unwrap_or_default()
    );
    for l in &sm.method_order {
        if let Some(m) = sm.methods.get(l) {
            let _ = writeln!(
                s,
                "- `{l}`: `{}` with `{}`",
                m.method,
                serde_json::to_string(&m.params).unwrap_or_default()
            );
        }
    }
    if !sm.notes.is_empty() {
        let _ = writeln!(
            s,
            "\nSettings the paper does not give, and what this file chose:\n"
        );
        for n in &sm.notes {
            let _ = writeln!(s, "- {n}");
        }
    }
    s.push('\n');
}

/// The method with the best mean over episodes (by the measure's direction).
pub fn best(sm: &Summary) -> Option<(&str, &super::results::MethodSummary)> {
    let sign = if sm.measure.higher_is_better() {
        1.0
    } else {
        -1.0
    };
    sm.method_order
        .iter()
        .filter_map(|l| sm.methods.get(l).map(|m| (l.as_str(), m)))
        .filter(|(_, m)| m.mean_over_episodes.is_finite())
        .max_by(|a, b| (sign * a.1.mean_over_episodes).total_cmp(&(sign * b.1.mean_over_episodes)))
}

/// Writes `<out>/REPORT.md` (via a temporary file and a rename; a link or a special
/// file at that name is refused, not written through).
pub fn write(
    out: &Path,
    entries: &[Entry],
    total_wall_s: f64,
    quick: bool,
) -> Result<(), ExperimentError> {
    let path = out.join("REPORT.md");
    super::files::replace(&path, render(out, entries, total_wall_s, quick).as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::results::{CheckResult, MethodSummary};
    use crate::experiment::spec::Measure;
    use std::collections::BTreeMap;

    fn summary() -> Summary {
        let m = |mean: f64| MethodSummary {
            method: "random".into(),
            params: serde_json::json!({}),
            trials: 3,
            final_mean: mean,
            final_ci95: Some([mean - 1.0, mean + 1.0]),
            final_sd: Some(1.0),
            mean_over_episodes: mean,
            mean_over_episodes_ci95: Some([mean - 1.0, mean + 1.0]),
            mean_basis_size: 0.0,
            terminated_fraction: 0.5,
            mean_steps_last: 10.0,
            wall_s: 1.0,
            total_steps: 50_000,
            final_median: mean,
            stuck_trials: 1,
            trial_finals: vec![mean; 3],
        };
        let mut methods = BTreeMap::new();
        methods.insert("a".to_string(), m(-5.0));
        methods.insert("b".to_string(), m(-9.0));
        Summary {
            experiment: "x".into(),
            title: "X".into(),
            claim: "a beats b".into(),
            notes: vec!["episodes chosen".into()],
            measure: Measure::Return { window: 2 },
            trials: 3,
            episodes: 4,
            seed: 1,
            quick: false,
            version: "0".into(),
            domain: serde_json::json!({"env": "boyan-chain"}),
            policy: None,
            method_order: vec!["a".into(), "b".into()],
            methods,
            check: Some(CheckResult {
                better: "a".into(),
                than: "b".into(),
                on: CheckOn::Final,
                verdict: Verdict::Holds,
                explanation: "e".into(),
                other: Some((CheckOn::Mean, Verdict::NotResolved)),
                paired_final: None,
            }),
            wall_s: 2.5,
            not_shipped_from: None,
        }
    }

    #[test]
    fn report_marks_a_result_whose_id_poses_as_a_shipped_experiment() {
        let plain = render(
            Path::new("r"),
            &[Entry::Done(Box::new(summary()))],
            1.0,
            false,
        );
        assert!(!plain.contains("not the shipped"), "{plain}");
        let mut sm = summary();
        sm.experiment = "fig4-puddle".into();
        sm.not_shipped_from = Some("mine/x|y.toml".into());
        let r = render(Path::new("r"), &[Entry::Done(Box::new(sm))], 1.0, false);
        assert!(
            r.contains(
                "| [fig4-puddle](#fig4-puddle) (from mine/x\\|y.toml — not the shipped experiment fig4-puddle: settings differ) |"
            ),
            "{r}"
        );
        assert!(
            r.contains(
                "**Not the shipped experiment fig4-puddle.** This result comes from mine/x|y.toml"
            ),
            "{r}"
        );
    }

    #[test]
    fn report_states_claims_verdicts_settings_and_pending_runs() {
        let entries = vec![
            Entry::Done(Box::new(summary())),
            Entry::Failed {
                id: "y".into(),
                error: "boom".into(),
            },
            Entry::Pending { id: "z".into() },
        ];
        let r = render(Path::new("/nonexistent"), &entries, 12.0, false);
        assert!(
            r.contains("| [x](#x) | a vs b | holds (final) (mean over episodes: not resolved) |"),
            "{r}"
        );
        assert!(
            r.contains("On the mean over episodes instead: not resolved."),
            "{r}"
        );
        assert!(r.contains("| y | — | **failed** |") && r.contains("boom"));
        assert!(r.contains("| z | — | not run yet |"));
        assert!(r.contains("**Paper's claim.** a beats b"));
        assert!(
            r.contains("| a (random) | -5.000 | [-6.000, -4.000] |"),
            "{r}"
        );
        assert!(r.contains("3 trials × 4 episodes, seed 1") && r.contains("- episodes chosen"));
        assert!(r.contains("total run time 12.0 s") && r.contains("![x](x/curve.png)"));
        assert!(
            !r.contains("policy-a.png"),
            "policy plots are linked only when they exist"
        );
        assert!(
            !r.contains("Sarsa"),
            "no baseline line without a sarsa-lambda method"
        );
    }

    #[test]
    fn report_adds_a_line_beside_sarsa_lambda_when_it_ran() {
        let mut sm = summary();
        let mut sarsa = sm.methods["b"].clone();
        sarsa.method = "sarsa-lambda".into();
        // a: −5 ± 1 (final), sarsa: −3 ± 1 → a is worse, CIs do not overlap.
        sarsa.final_mean = -2.5;
        sarsa.final_ci95 = Some([-3.5, -1.5]);
        sarsa.mean_over_episodes = -5.5;
        sarsa.mean_over_episodes_ci95 = Some([-6.5, -4.5]);
        sm.methods.insert("sl".into(), sarsa);
        sm.method_order.push("sl".into());
        let b = baseline_check(&sm).unwrap();
        assert_eq!((b.better.as_str(), b.than.as_str()), ("a", "sl"));
        assert_eq!(b.verdict, Verdict::DoesNotHold);
        assert_eq!(b.other, Some((CheckOn::Mean, Verdict::NotResolved)));
        let r = render(
            Path::new("/nonexistent"),
            &[Entry::Done(Box::new(sm.clone()))],
            1.0,
            false,
        );
        assert!(
            r.contains("| ↳ beside Sarsa(λ) | a vs sl | does not hold (final) (mean over episodes: not resolved) |"),
            "{r}"
        );
        assert!(r.contains("**Beside Sarsa(λ)**"), "{r}");
        assert!(
            r.contains("a better than sl — **does not hold** in this run"),
            "{r}"
        );
        // Without a claim check there is nothing to compare.
        sm.check = None;
        assert!(baseline_check(&sm).is_none());
    }

    #[test]
    fn report_checks_the_planner_against_sarsa_lambda_and_online_em() {
        let mut sm = summary();
        sm.check = None;
        assert!(planner_checks(&sm).is_empty(), "no planner ran");
        let base = sm.methods["a"].clone();
        let with = |method: &str, mean: f64| {
            let mut m = base.clone();
            m.method = method.into();
            m.mean_over_episodes = mean;
            m.mean_over_episodes_ci95 = Some([mean - 1.0, mean + 1.0]);
            m
        };
        for (label, method, mean) in [
            ("cluster-rmax", "cluster-rmax", -10.0),
            ("sarsa", "sarsa-lambda", -20.0),
            ("online-em-paper", "online-em", -30.0),
            ("online-em", "online-em", -10.5),
        ] {
            sm.methods.insert(label.into(), with(method, mean));
            sm.method_order.push(label.into());
        }
        let p = planner_checks(&sm);
        let pairs: Vec<_> = p
            .iter()
            .map(|c| (c.better.as_str(), c.than.as_str(), c.verdict))
            .collect();
        // The label named as the method is preferred over an earlier one of that method.
        assert_eq!(
            pairs,
            [
                ("cluster-rmax", "sarsa", Verdict::Holds),
                ("cluster-rmax", "online-em", Verdict::NotResolved)
            ]
        );
        assert!(p.iter().all(|c| c.on == CheckOn::Mean));
        let r = render(
            Path::new("/nonexistent"),
            &[Entry::Done(Box::new(sm))],
            1.0,
            false,
        );
        assert!(
            r.contains("| ↳ the planner | cluster-rmax vs sarsa | holds (mean over episodes)"),
            "{r}"
        );
        assert!(r.contains("**The planner** (beyond the paper): cluster-rmax better than online-em — **not resolved**"), "{r}");
    }
}
