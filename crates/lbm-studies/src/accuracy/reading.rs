//! The document's reading and goal check: numbers that compare the
//! configurations, and whether the two-way patch meets its accuracy goal,
//! with why not where it misses, all from this run's rows.

use std::fmt::Write as _;

use super::cases::{self, Case, Layout};
use super::report::{Fit, capitalise, find, sci, secs};
use super::runner::{Config, Device, Outcome, Row};

/// Numbers that compare configurations, from this run.
pub(super) fn reading(w: &mut String, o: &Outcome) {
    let _ = writeln!(w, "## Reading\n");
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    for &case in &o.cases {
        // The finest resolution at which the coarse and the one-level patch layouts ran on CPU f64 (else CPU f32).
        let need = [Layout::Coarse, Layout::PatchPopulations, Layout::PatchMoments, Layout::PatchTwoWay];
        let pick = |device: Device| {
            let mut res: Vec<usize> = o.rows.iter().filter(|r| r.case == case).map(|r| r.res).collect();
            res.sort();
            res.dedup();
            res.into_iter().rev().find(|&r| need.iter().all(|&l| get(case, l, device, r).is_some_and(|x| x.on_curve())))
        };
        let (device, res) = match (pick(Device::CpuF64), pick(Device::CpuF32)) {
            (Some(r), _) => (Device::CpuF64, r),
            (None, Some(r)) => (Device::CpuF32, r),
            _ => continue,
        };
        let coarse = get(case, Layout::Coarse, device, res).expect("picked");
        let parts: Vec<String> = Layout::ALL[1..]
            .iter()
            .map(|&l| match get(case, l, device, res) {
                Some(r) if r.on_curve() => format!(
                    "{} {:.2}x the error in {:.1}x the time",
                    l.short(),
                    r.error / coarse.error,
                    r.wall_s() / coarse.wall_s()
                ),
                Some(_) => format!("{} is the reference's grid here", l.short()),
                None => format!("{} not run", l.short()),
            })
            .collect();
        let _ = writeln!(
            w,
            "- {}, {} = {res}, {}: against uniform coarse (error {}, {} s): {}.",
            case.name(),
            case.res_symbol(),
            device.name(),
            sci(coarse.error),
            secs(coarse.wall_s()),
            parts.join("; ")
        );
    }
    for (a, b) in [(Device::CpuF32, Device::CpuF64), (Device::GpuF32, Device::CpuF32)] {
        let mut pairs: Vec<(f64, &Row)> = Vec::new();
        for r in o.rows.iter().filter(|r| r.config.device == a && r.on_curve()) {
            if let Some(q) = get(r.case, r.config.layout, b, r.res).filter(|q| q.on_curve()) {
                pairs.push((r.error / q.error - 1.0, r));
            }
        }
        let Some(&(worst, at)) = pairs.iter().max_by(|x, y| x.0.abs().total_cmp(&y.0.abs())) else { continue };
        let big: Vec<String> = pairs
            .iter()
            .filter(|(d, _)| d.abs() > 0.01)
            .map(|(d, r)| {
                format!(
                    "{} {} {} = {} ({:+.0} %)",
                    r.case.name(),
                    r.config.layout.short(),
                    r.case.res_symbol(),
                    r.res,
                    100.0 * d
                )
            })
            .collect();
        let _ = writeln!(
            w,
            "- {} against {}, the same runs ({} pairs): the errors differ by at most {:.2e} (relative, {} minus {} \
             over {}), at {}, {}, {} = {}{}.",
            a.name(),
            b.name(),
            pairs.len(),
            worst.abs(),
            a.name(),
            b.name(),
            b.name(),
            at.case.name(),
            at.config.layout.name(),
            at.case.res_symbol(),
            at.res,
            if big.is_empty() {
                "; no pair differs by more than 1 %".to_string()
            } else {
                format!("; by more than 1 %: {}", big.join(", "))
            }
        );
        if a == Device::CpuF32 && !pairs.iter().all(|(d, _)| d.abs() <= 0.01) {
            let _ = writeln!(
                w,
                "  These are f32 round-off, not discretisation: they grow with the number of steps and as the error \
                 itself gets small (a steady or slowly changing state rounds the same way every step, so the \
                 round-off adds up instead of averaging out). Where they reach tens of percent the f32 points leave \
                 the f64 line, and the f32 fitted order of that curve is not the scheme's."
            );
        }
    }
    let _ = writeln!(
        w,
        "- One-way coupling (paper, moments): the coarse grid never reads the patch, so the patch receives the \
         coarse solution's error through its interface every substep and cannot remove it (docs/numerics.md). \
         In the analytic cases the error is spread over the whole domain and arrives through the interface, so \
         the patch error follows the coarse error, plus what the interpolation adds at the interface (patch \
         nodes between coarse nodes), rather than the uniform fine one; near the sphere part of the error is \
         made at the obstacle, inside the patch, and that part the patch resolves."
    );
    // Two-way: inside and outside the patch box against the coarse grid alone.
    let mut parts = Vec::new();
    for &case in o.cases.iter().filter(|&&c| c != Case::Sphere) {
        for d in [Device::CpuF64, Device::CpuF32] {
            let top = o
                .rows
                .iter()
                .filter(|r| r.case == case && r.config.device == d)
                .map(|r| r.res)
                .filter(|&r| {
                    get(case, Layout::PatchTwoWay, d, r).is_some() && get(case, Layout::Coarse, d, r).is_some()
                })
                .max();
            let Some(res) = top else { continue };
            let (t, c) = (
                get(case, Layout::PatchTwoWay, d, res).expect("found"),
                get(case, Layout::Coarse, d, res).expect("found"),
            );
            let (to, co) = (t.error_outside.unwrap_or(f64::NAN), c.error_outside.unwrap_or(f64::NAN));
            parts.push(format!(
                "{} ({} = {res}, {}) {:.2}x inside, {:.2}x outside",
                case.name(),
                case.res_symbol(),
                d.name(),
                t.error / c.error,
                to / co
            ));
            break;
        }
    }
    let _ = writeln!(
        w,
        "- Two-way coupling writes the fine solution back onto the coarse nodes under the patch after every coarse \
         step, so the coarse grid outside carries the patch's solution away instead of its own, and the patch is \
         driven by that. Its error against the uniform coarse run's, inside the patch box and outside it (where \
         no patch covers the domain): {}.\n",
        if parts.is_empty() { "no analytic case ran".to_string() } else { parts.join("; ") }
    );
}

/// Whether `value` meets `goal` (at most), and by how much it misses, in words.
fn verdict(value: f64, goal: f64, what: &str) -> String {
    if value <= goal { "**met**".to_string() } else { format!("**missed**, {what} {:.2}x the goal", value / goal) }
}

/// The accuracy goal of the two-way patch, checked on this run's numbers.
pub(super) fn goal_check(w: &mut String, o: &Outcome, fits: &[Fit]) {
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    let resolutions = |case: Case| {
        let mut v: Vec<usize> = o.rows.iter().filter(|r| r.case == case).map(|r| r.res).collect();
        v.sort();
        v.dedup();
        v
    };
    let _ = writeln!(w, "## Goal check\n");
    let _ = writeln!(
        w,
        "The goal of the two-way patch: on flow past a sphere, its velocity error near the sphere at most 1.5 \
         times and its C_d within 1 % of the uniform fine grid at the same fine spacing, in at most 1/3 of its \
         wall time; on the analytic cases, its error no larger than the uniform coarse error. Measured on this \
         run, at the finest resolution where both runs of a comparison are points of their curves (CPU f64 \
         where it has one, else CPU f32).\n"
    );
    let pick = |case: Case, a: Layout, b: Layout| {
        let ok = |l: Layout, d: Device, r: usize| get(case, l, d, r).is_some_and(|x| x.on_curve());
        let mut best: Option<(Device, usize)> = None;
        for d in [Device::CpuF64, Device::CpuF32] {
            if let Some(r) = resolutions(case).into_iter().rev().find(|&r| ok(a, d, r) && ok(b, d, r))
                && best.is_none_or(|(_, br)| r > br)
            {
                best = Some((d, r));
            }
        }
        best
    };
    if o.cases.contains(&Case::Sphere) {
        let case = Case::Sphere;
        match pick(case, Layout::PatchTwoWay, Layout::Fine) {
            Some((d, res)) => {
                let tw = get(case, Layout::PatchTwoWay, d, res).expect("picked");
                let fine = get(case, Layout::Fine, d, res).expect("picked");
                let ratio = tw.error / fine.error;
                let (cd_t, cd_f) = (tw.drag.map_or(f64::NAN, |x| x[1]), fine.drag.map_or(f64::NAN, |x| x[1]));
                let dcd = (cd_t / cd_f - 1.0).abs();
                let time = tw.wall_s() / fine.wall_s();
                let _ = writeln!(w, "Flow past a sphere, D = {res}, {}:\n", d.name());
                let _ =
                    writeln!(w, "| quantity | two-way patch | uniform fine | ratio or difference | goal | verdict |");
                let _ = writeln!(w, "|---|---|---|---|---|---|");
                let _ = writeln!(
                    w,
                    "| velocity error near the sphere | {} | {} | {ratio:.2}x | <= 1.5x | {} |",
                    sci(tw.error),
                    sci(fine.error),
                    verdict(ratio, 1.5, "the error ratio is")
                );
                let _ = writeln!(
                    w,
                    "| C_d | {cd_t:.4} | {cd_f:.4} | {:.2} % | <= 1 % | {} |",
                    100.0 * dcd,
                    verdict(dcd, 0.01, "the C_d difference is")
                );
                let _ = writeln!(
                    w,
                    "| wall time | {} s | {} s | {time:.2}x | <= 0.33x | {} |",
                    secs(tw.wall_s()),
                    secs(fine.wall_s()),
                    verdict(time, 1.0 / 3.0, "the time ratio is")
                );
                let _ = writeln!(w);
                sphere_why(w, o, d, res, (ratio, dcd, time));
                // The reference's own resolution: no error to compare, but C_d and time.
                let top = *resolutions(case).last().expect("rows");
                let r = o.rows.iter().find(|r| r.case == case && r.reference);
                if let (Some(r), Some(t)) = (r, get(case, Layout::PatchTwoWay, Device::CpuF32, top))
                    && top != res
                {
                    let (a, b) = (t.drag.map_or(f64::NAN, |x| x[1]), r.drag.map_or(f64::NAN, |x| x[1]));
                    let _ = writeln!(
                        w,
                        "At D = {top} the uniform fine run is the reference itself (its error is 0 by definition), \
                         so only C_d and time compare there: two-way patch C_d {a:.4} against {b:.4} ({:.2} %, goal \
                         1 %), {} s against {} s ({:.2}x, goal 0.33x), CPU f32; its velocity error against the \
                         reference is {}.\n",
                        100.0 * (a / b - 1.0).abs(),
                        secs(t.wall_s()),
                        secs(r.wall_s()),
                        t.wall_s() / r.wall_s(),
                        sci(t.error)
                    );
                }
            }
            None => {
                let _ = writeln!(
                    w,
                    "Flow past a sphere: no resolution where both the two-way patch and the uniform fine grid are points.\n"
                );
            }
        }
    }
    let analytic: Vec<Case> = o.cases.iter().copied().filter(|&c| c != Case::Sphere).collect();
    if !analytic.is_empty() {
        let _ = writeln!(
            w,
            "Analytic cases, two-way patch error over uniform coarse error (goal <= 1), at the finest resolution \
             and the largest ratio over all the resolutions run on that device:\n"
        );
        let _ =
            writeln!(w, "| case | device | finest | two-way | uniform coarse | ratio | largest ratio (at) | verdict |");
        let _ = writeln!(w, "|---|---|---|---|---|---|---|---|");
        let mut missed = Vec::new();
        for case in analytic {
            let Some((d, res)) = pick(case, Layout::PatchTwoWay, Layout::Coarse) else { continue };
            let ratio_at = |r: usize| {
                let a = get(case, Layout::PatchTwoWay, d, r).filter(|x| x.on_curve())?;
                let b = get(case, Layout::Coarse, d, r).filter(|x| x.on_curve())?;
                Some(a.error / b.error)
            };
            let tw = get(case, Layout::PatchTwoWay, d, res).expect("picked");
            let co = get(case, Layout::Coarse, d, res).expect("picked");
            let (worst, at) = resolutions(case)
                .into_iter()
                .filter_map(|r| ratio_at(r).map(|x| (x, r)))
                .fold((0.0f64, res), |acc, x| if x.0 > acc.0 { x } else { acc });
            let _ = writeln!(
                w,
                "| {} | {} | {} = {res} | {} | {} | {:.2} | {worst:.2} ({} = {at}) | {} |",
                case.name(),
                d.name(),
                case.res_symbol(),
                sci(tw.error),
                sci(co.error),
                tw.error / co.error,
                case.res_symbol(),
                verdict(worst, 1.0, "the largest ratio is")
            );
            if worst > 1.0 {
                missed.push((case, d, res));
            }
        }
        let _ = writeln!(w);
        analytic_why(w, o, fits, &missed);
    }
}

/// Why the sphere's goals were missed, from the run's own numbers.
fn sphere_why(w: &mut String, o: &Outcome, d: Device, res: usize, (ratio, dcd, time): (f64, f64, f64)) {
    let get = |layout: Layout| {
        o.rows.iter().find(|r| r.case == Case::Sphere && r.config == Config { layout, device: d } && r.res == res)
    };
    let cd = |l: Layout| get(l).and_then(|r| r.drag).map_or(f64::NAN, |x| x[1]);
    let (Some(tw), Some(fine)) = (get(Layout::PatchTwoWay), get(Layout::Fine)) else { return };
    if ratio > 1.5 {
        let _ = writeln!(
            w,
            "- Velocity error: missed by {:.2}x; see the C_d item for where the two-way flow differs.",
            ratio / 1.5
        );
    }
    if dcd > 0.01 {
        let (t, f, c) = (cd(Layout::PatchTwoWay), cd(Layout::Fine), cd(Layout::Coarse));
        let share = (t - f) / (c - f);
        let one_way: Vec<String> = [Layout::PatchPopulations, Layout::PatchMoments]
            .iter()
            .filter(|&&l| cd(l).is_finite())
            .map(|&l| format!("{} {:.4} ({:+.2} %)", l.short(), cd(l), 100.0 * (cd(l) / f - 1.0)))
            .collect();
        // The same gap at every D that both ran (the reference included: it has a C_d).
        let at_d = |layout: Layout, r: usize| {
            o.rows
                .iter()
                .find(|x| x.case == Case::Sphere && x.config == Config { layout, device: d } && x.res == r)
                .and_then(|x| x.drag)
                .map(|x| x[1])
        };
        let mut ds: Vec<usize> = o.rows.iter().filter(|x| x.case == Case::Sphere).map(|x| x.res).collect();
        ds.sort();
        ds.dedup();
        let gaps: Vec<String> = ds
            .iter()
            .filter_map(|&r| {
                let (a, b) = (at_d(Layout::PatchTwoWay, r)?, at_d(Layout::Fine, r)?);
                Some(format!("D = {r}: {:+.2} %", 100.0 * (a / b - 1.0)))
            })
            .collect();
        let analytic = match analytic_met(o) {
            Some(true) => {
                "The analytic cases, which have no obstacle, meet their goal, and there two-way coupling leaves the \
                 coarse grid's error outside the patch no larger than alone (see Reading); so the candidate is the coupling next to \
                 the obstacle rather than the coupling as such: the coarse nodes under the patch take the fine \
                 state right beside the coarse grid's own, coarser staircase of the sphere, and what the coarse \
                 grid makes of that reaches the patch through its interface, D/2 from the sphere upstream and to \
                 the sides. These runs do not settle it; a patch with more room around the sphere, or a \
                 restriction that leaves out the coarse nodes next to the coarse obstacle, would."
            }
            _ => {
                "The analytic cases miss their goal too (below): the coupling makes the coarse solution worse, \
                 and that reaches the patch through its interface, D/2 from the sphere upstream and to the sides."
            }
        };
        let _ = writeln!(
            w,
            "- C_d: missed by {:.1}x. The two-way C_d {t:.4} lies {} the uniform fine grid's {f:.4} and the uniform \
             coarse grid's {c:.4} ({:.0} % of the way to the coarse one), while the one-way patches on the same box \
             have {}; two-way against uniform fine on {}: {}; the two-level layout, with two couplings, has \
             C_d {:.4} at this D. The sphere lies wholly inside the patch, so in every patch layout its force is \
             the patch's own momentum exchange; what two-way changes is the coarse grid the patch sits in. {analytic}",
            dcd / 0.01,
            if (t - f) * (t - c) < 0.0 { "between" } else { "outside the range of" },
            100.0 * share,
            one_way.join(" and "),
            d.name(),
            gaps.join(", "),
            cd(Layout::TwoLevel),
        );
    }
    if time > 1.0 / 3.0 {
        let st = &tw.stages;
        let secs_of = |x: std::time::Duration| x.as_secs_f64();
        let coupling = secs_of(st.spatial) + secs_of(st.temporal_rescale) + secs_of(st.restrict);
        let _ = writeln!(
            w,
            "- Wall time: missed by {:.2}x. The two-way run does {:.2} of the uniform fine run's cell updates, so \
             a patch costing only its cells would take about that share of the time; it took {time:.2}x. Of its \
             {} s of stepping, {} s went to the coarse step, {} s to the fine steps and {} s to the coupling \
             ({} s spatial interpolation: 27 coarse nodes per interface node for the tri-quadratic moments, and \
             the interface is {:.0} % of the patch's nodes at this D; {} s temporal interpolation and rescaling; \
             {} s restriction), {:.0} % of the stepping. The uniform fine grid runs at {:.1} MLUPS, the two-way \
             run at {:.1}: the small fine grid and the per-node coupling work do not vectorise as the one big \
             grid does. The ratio falls with D (the interface grows as D^2, the patch as D^3): see the line \
             below for the largest D.",
            time * 3.0,
            tw.updates as f64 / fine.updates as f64,
            secs(tw.step_s),
            secs(secs_of(st.coarse)),
            secs(secs_of(st.fine)),
            secs(coupling),
            secs(secs_of(st.spatial)),
            100.0 * interface_share(res),
            secs(secs_of(st.temporal_rescale)),
            secs(secs_of(st.restrict)),
            100.0 * coupling / tw.step_s,
            fine.updates as f64 / fine.step_s / 1e6,
            tw.updates as f64 / tw.step_s / 1e6,
        );
    }
    let _ = writeln!(w);
}

/// Whether the two-way patch meets the analytic goal (error at most the
/// uniform coarse one) at the finest resolution of every analytic case run.
fn analytic_met(o: &Outcome) -> Option<bool> {
    let mut all = None;
    for &case in o.cases.iter().filter(|&&c| c != Case::Sphere) {
        for d in [Device::CpuF64, Device::CpuF32] {
            let find_at = |l: Layout, r: usize| {
                o.rows.iter().find(|x| x.case == case && x.config == Config { layout: l, device: d } && x.res == r)
            };
            let top = o
                .rows
                .iter()
                .filter(|x| x.case == case && x.config.device == d)
                .map(|x| x.res)
                .filter(|&r| find_at(Layout::PatchTwoWay, r).is_some() && find_at(Layout::Coarse, r).is_some())
                .max();
            if let Some(r) = top {
                let ok = find_at(Layout::PatchTwoWay, r).expect("found").error
                    <= find_at(Layout::Coarse, r).expect("found").error;
                all = Some(all.unwrap_or(true) && ok);
                break;
            }
        }
    }
    all
}

/// The share of the sphere patch's nodes on its interface at resolution `res`.
fn interface_share(res: usize) -> f64 {
    let p = cases::Setup::new(Case::Sphere, res, false).patch;
    let d = p.dims.arr();
    let all = (d[0] * d[1] * d[2]) as f64;
    let inner = ((d[0] - 2) * (d[1] - 2) * (d[2] - 2)) as f64;
    (all - inner) / all
}

/// Why the analytic cases missed, from the run's own numbers.
fn analytic_why(w: &mut String, o: &Outcome, fits: &[Fit], missed: &[(Case, Device, usize)]) {
    if missed.is_empty() {
        return;
    }
    let get = |case: Case, layout: Layout, device: Device, res: usize| {
        o.rows.iter().find(|r| r.case == case && r.config == Config { layout, device } && r.res == res)
    };
    for &(case, d, res) in missed {
        let (Some(tw), Some(co)) = (get(case, Layout::PatchTwoWay, d, res), get(case, Layout::Coarse, d, res)) else {
            continue;
        };
        let order = |l: Layout| find(fits, case, Config { layout: l, device: d }).and_then(|f| f.order);
        let one = get(case, Layout::PatchMoments, d, res).map_or(f64::NAN, |r| r.error / co.error);
        let (ot, oc) = (tw.error_outside.unwrap_or(f64::NAN), co.error_outside.unwrap_or(f64::NAN));
        let kind = match order(Layout::PatchTwoWay) {
            Some(p) if p >= 1.5 => format!(
                "its fitted order is {p:.2} (uniform coarse {:.2}), so the coupling adds a larger second-order error \
                 constant, not a loss of order",
                order(Layout::Coarse).unwrap_or(f64::NAN)
            ),
            Some(p) if p < 0.5 => format!(
                "its fitted order is {p:.2}: the error does not fall with h, a defect rather than a discretisation \
                 error"
            ),
            Some(p) => format!("its fitted order is {p:.2}"),
            None => "no order (one point)".to_string(),
        };
        let _ = writeln!(
            w,
            "- {}, {} = {res}: missed by {:.2}x at this resolution. Outside the patch box, where no patch covers \
             the domain, the two-way run's error is {} against the uniform coarse run's {} ({:.2}x){}; the \
             one-way moment patch on the same box has {:.2}x the coarse error. {}.",
            case.name(),
            case.res_symbol(),
            tw.error / co.error,
            sci(ot),
            sci(oc),
            ot / oc,
            if ot > oc {
                ": two-way coupling makes the coarse grid's own solution worse, and the patch, driven by it through \
                 its interface, follows"
            } else {
                ": the coarse grid outside is no worse than alone, so the excess is made inside the patch box"
            },
            one,
            capitalise(&kind)
        );
    }
    let _ = writeln!(
        w,
        "\nWhy the restriction adds error is not settled by these runs. It is exact for uniform states and for the \
         equilibrium of a linear field, and coarse -> fine -> coarse returns a state to round-off (tests/two_way.rs), \
         so what it adds comes from states that vary across the patch: the fine non-equilibrium part, rescaled by \
         n tau_c / tau_f and written next to coarse nodes that computed their own, and the band between the \
         interface and the restricted nodes, where coarse values of the coarse grid's own making meet restricted \
         ones (docs/numerics.md). In the analytic cases the patch box is a quarter (Taylor-Green) or half (shear \
         wave, channel) of the domain, so the error the coarse grid makes outside it reaches the patch from every side; the goal is \
         lbm-core's to meet, and these rows are its measurement.\n"
    );
}
