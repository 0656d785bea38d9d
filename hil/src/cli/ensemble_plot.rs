//! `hil ensemble-plot`: the detumble-time distribution of ensembles.

use super::common::figures_line;
use super::{Command, Exit};
use crate::ensemble::{self, records};
use plant::output;
use std::path::PathBuf;

/// The figure's files in `--out`.
const FIGURES: [&str; 2] = ["detumble_cdf.png", "detumble_cdf.svg"];

/// `hil ensemble-plot`'s flags.
#[derive(clap::Args)]
pub(crate) struct EnsemblePlotArgs {
    /// Files written by `hil ensemble` (shards of one or more ensembles).
    files: Vec<PathBuf>,
    /// Output folder (created); existing figures only with --force.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Overwrite existing detumble_cdf.png/.svg.
    #[arg(long)]
    force: bool,
}

impl Command for EnsemblePlotArgs {
    fn validate(&self) -> Result<(), String> {
        if self.files.is_empty() {
            return Err("ensemble-plot: give the JSON-lines files of the ensembles".into());
        }
        FIGURES
            .iter()
            .try_for_each(|f| output::check_new_file(&self.out.join(f), self.force))
    }

    fn plan(&self) -> Result<outputs::Plan, String> {
        let mut p = outputs::Plan::new("hil ensemble-plot");
        for f in &self.files {
            p.input(f);
        }
        for f in FIGURES {
            p.file(self.out.join(f));
        }
        Ok(p)
    }

    fn execute(self) -> Result<Exit, String> {
        let curves = cdf_curves(records::read_files(&self.files)?)?;
        let files = plot::plot_detumble_cdf(&curves, &self.out).map_err(|e| e.to_string())?;
        println!("{}", figures_line(&files));
        Ok(0)
    }
}

/// One CDF curve per ensemble in `all` (grouped by their settings, each checked as by merge).
fn cdf_curves(all: Vec<records::Located>) -> Result<Vec<plot::CdfCurve>, String> {
    let mut groups: Vec<(Option<ensemble::EnsembleInfo>, Vec<records::Located>)> = Vec::new();
    for l in all {
        let info = l.record.ensemble().cloned();
        match groups.iter_mut().find(|(i, _)| *i == info) {
            Some((_, v)) => v.push(l),
            None => groups.push((info, vec![l])),
        }
    }
    let mut curves = Vec::new();
    for (_, g) in groups {
        let m = records::merge(g)?;
        if let Some(why) = m.incomplete() {
            eprintln!("hil: ensemble-plot: incomplete ensemble: {why}");
        }
        let (controller, duration_s) = match &m.info {
            Some(i) => (i.controller.clone(), i.duration_s),
            None => (
                m.results
                    .first()
                    .map(|r| r.controller.clone())
                    .unwrap_or_default(),
                m.results
                    .iter()
                    .filter_map(|r| r.detumble_all_s)
                    .fold(0.0, f64::max),
            ),
        };
        let st = ensemble::stats(&m.results);
        curves.push(plot::CdfCurve {
            name: format!(
                "{controller} ({}/{} detumbled{})",
                st.detumbled,
                st.runs,
                m.info
                    .as_ref()
                    .map(|i| format!(
                        ", sigma {} rad/s{}, scenario {}",
                        i.sigma_rad_s,
                        if i.dispersions_hash == "none" {
                            ""
                        } else {
                            ", dispersed"
                        },
                        &i.scenario_hash[..8.min(i.scenario_hash.len())]
                    ))
                    .unwrap_or_default()
            ),
            times_min: m
                .results
                .iter()
                .filter(|r| !r.diverged)
                .filter_map(|r| r.detumble_all_s.map(|t| t / 60.0))
                .collect(),
            members: m.results.len() + m.failed.len() + m.missing.len(),
            horizon_min: duration_s / 60.0,
        });
    }
    Ok(curves)
}
