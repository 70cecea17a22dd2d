//! `stability.csv`: one line per case, its set-up and how it ended.

use std::fmt::Write as _;

use lbm_core::error::GridId;
use lbm_core::refine::tau_fine;

use super::cases::{Config, reynolds};
use super::runner::{CaseResult, Outcome};

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

/// One line per case.
pub(super) fn csv_text(results: &[CaseResult], steps: u64) -> String {
    let mut s = String::from(
        "model,grid,coupling,filter,levels,ratio,tau,tau_fine,u,mach,reynolds,steps_run,stable,stop_step,\
         failed_grid,cell_x,cell_y,cell_z,check,quantity,value,max_mach,mach_warning,wall_s\n",
    );
    for r in results {
        let c = &r.case;
        let mut f: Vec<String> = vec![
            c.model.csv().into(),
            c.config.csv(),
            match c.config {
                Config::Uniform => String::new(),
                Config::OneWay(_) => "one-way".into(),
                _ => "two-way".into(),
            },
            matches!(c.config, Config::Filtered(_)).to_string(),
            c.config.patches().len().to_string(),
            c.config.ratio().unwrap_or(1).to_string(),
            c.tau.to_string(),
            c.config.ratio().map_or(String::new(), |n| round_sig(tau_fine(c.tau, n), 6).to_string()),
            c.u.to_string(),
            format!("{:.4}", c.u / lbm_core::grid::CS),
            format!("{:.0}", reynolds(c.tau, c.u)),
        ];
        match &r.outcome {
            Outcome::Stable { max_mach } => {
                f.extend([steps.to_string(), "true".into()]);
                f.extend(std::iter::repeat_n(String::new(), 8));
                f.push(format!("{max_mach:.4}"));
            }
            Outcome::Unstable { step, grid, cell, kind, quantity, value } => {
                let g = match grid {
                    GridId::Coarse => "coarse".to_string(),
                    GridId::Patch(i) => format!("patch{i}"),
                };
                f.extend([step.to_string(), "false".into(), step.to_string(), g]);
                f.extend(cell.iter().map(|x| x.to_string()));
                f.extend([kind.csv().into(), csv_field(quantity), format!("{value:.4e}"), String::new()]);
            }
        }
        f.extend([r.warned.to_string(), format!("{:.3}", r.wall_s)]);
        let _ = writeln!(s, "{}", f.join(","));
    }
    s
}

/// `x` rounded to `digits` significant digits (tau_f = 0.5004 rather than 0.5003999999999999).
pub(super) fn round_sig(x: f64, digits: i32) -> f64 {
    if x == 0.0 || !x.is_finite() {
        return x;
    }
    let p = 10f64.powi(digits - 1 - x.abs().log10().floor() as i32);
    (x * p).round() / p
}
