//! The cases of `lbm stability`: the channel and its sphere, the patch
//! boxes, the (tau, u) maps, the collision models and the grid
//! configurations, each with its names in text and in the CSV.

use lbm_core::prelude::*;
use lbm_core::refine::{Coupling, InterpMode, PatchSpec};

/// Channel, coarse cells (x along the flow).
pub(super) const DIMS: [usize; 3] = [32, 16, 16];
/// Sphere centre (coarse units): a third of the way down the channel, on its axis.
pub(super) const CENTER: [f64; 3] = [10.0, 7.5, 7.5];
/// Sphere radius, coarse cells.
pub(super) const RADIUS: f64 = 3.0;
/// Lower corner of the patch (coarse units): a multiple of 1/4, so on the fine lattice for n = 2 and 4.
pub(super) const PATCH_LO: [f64; 3] = [6.0, 3.5, 3.5];
/// Coarse cells the patch spans per axis: [6, 14] x [3.5, 11.5]^2 holds the
/// sphere ([7, 13] x [4.5, 10.5]^2) with a coarse cell to spare on every side.
pub(super) const PATCH_SPAN: [usize; 3] = [8, 8, 8];
/// The nested configuration's inner patch: [6.5, 13.5] x [4, 11]^2 (coarse
/// units), half a coarse cell (one cell of the outer patch, the least the
/// nesting allows) inside the outer patch's interface and half a coarse cell
/// around the sphere.
pub(super) const NESTED_LO: [f64; 3] = [6.5, 4.0, 4.0];
pub(super) const NESTED_SPAN: [usize; 3] = [7, 7, 7];
/// TRT's magic parameter: 1/4, the usual stability choice.
pub(super) const TRT_MAGIC: f64 = 0.25;

/// tau values of the full map: tau - 1/2 from 1e-4 to 0.3, about three per decade.
pub(super) const TAUS: [f64; 8] = [0.5001, 0.5003, 0.501, 0.503, 0.51, 0.53, 0.6, 0.8];
/// Inlet velocities of the full map (lattice units; c_s = 0.577).
pub(super) const US: [f64; 6] = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3];
/// The `--quick` map: the extremes of both axes.
pub(super) const QUICK_TAUS: [f64; 2] = [0.5001, 0.8];
pub(super) const QUICK_US: [f64; 2] = [0.05, 0.3];

/// A collision model of the map's rows.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Model {
    Bgk,
    Trt,
    Regularized,
}

impl Model {
    pub(super) const ALL: [Model; 3] = [Model::Bgk, Model::Trt, Model::Regularized];
    pub(super) fn collision(self) -> Collision {
        match self {
            Model::Bgk => Collision::Bgk,
            Model::Trt => Collision::Trt { magic: TRT_MAGIC },
            Model::Regularized => Collision::Regularized,
        }
    }
    pub(super) fn name(self) -> &'static str {
        match self {
            Model::Bgk => "BGK",
            Model::Trt => "TRT",
            Model::Regularized => "regularised",
        }
    }
    /// Relative cost per cell update (the regularised rescaling is per node
    /// and several times the BGK one), for the order of the runs.
    pub(super) fn cost(self) -> usize {
        match self {
            Model::Bgk => 1,
            Model::Trt => 2,
            Model::Regularized => 4,
        }
    }
    pub(super) fn csv(self) -> &'static str {
        match self {
            Model::Bgk => "bgk",
            Model::Trt => "trt",
            Model::Regularized => "regularized",
        }
    }
}

/// The grids of a case: the coarse grid alone, or with patches around the sphere.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Config {
    /// The coarse grid alone.
    Uniform,
    /// The paper's patch of ratio n: one-way, populations interpolated.
    OneWay(usize),
    /// The project's normal patch of ratio n: two-way, moments interpolated
    /// (tri-quadratic), no filter.
    TwoWay(usize),
    /// The two-way patch of ratio n with Lagrava's filter in the restriction.
    Filtered(usize),
    /// A two-way patch of ratio 2 with a two-way patch of ratio 2 nested in it
    /// around the sphere (ratio 4 to the coarse grid there).
    Nested,
}

impl Config {
    /// Every configuration, in the order of the tables and the figure's columns.
    pub(super) const ALL: [Config; 7] = [
        Config::Uniform,
        Config::OneWay(2),
        Config::OneWay(4),
        Config::TwoWay(2),
        Config::TwoWay(4),
        Config::Filtered(2),
        Config::Nested,
    ];
    /// The configurations run on the whole map; the others run only at the
    /// frontier of [`FRONTIER_BASE`] (see [`frontier`]), to keep the
    /// command's time within 1.5x of the map without them.
    pub(super) fn full_map(self) -> bool {
        matches!(self, Config::Uniform | Config::OneWay(_) | Config::TwoWay(_))
    }
    pub(super) fn name(self) -> String {
        match self {
            Config::Uniform => "uniform".into(),
            Config::OneWay(n) => format!("patch n = {n}"),
            Config::TwoWay(n) => format!("two-way n = {n}"),
            Config::Filtered(n) => format!("two-way n = {n}, filtered"),
            Config::Nested => "two-way nested n = 2 + 2".into(),
        }
    }
    pub(super) fn csv(self) -> String {
        match self {
            Config::Uniform => "uniform".into(),
            Config::OneWay(n) => format!("n{n}"),
            Config::TwoWay(n) => format!("n{n}-two-way"),
            Config::Filtered(n) => format!("n{n}-two-way-filter"),
            Config::Nested => "n2x2-two-way".into(),
        }
    }
    /// Ratio of the finest grid to the coarse grid (`None`: uniform).
    pub(super) fn ratio(self) -> Option<usize> {
        match self {
            Config::Uniform => None,
            Config::OneWay(n) | Config::TwoWay(n) | Config::Filtered(n) => Some(n),
            Config::Nested => Some(4),
        }
    }
    /// One-way: the coarse grid never reads a patch, so it runs as in the uniform case.
    pub(super) fn one_way(self) -> bool {
        matches!(self, Config::OneWay(_))
    }
    /// The patches, parents first: (index of the parent in this list, spec,
    /// ratio of this patch to the coarse grid).
    pub(super) fn patches(self) -> Vec<(Option<usize>, PatchSpec, usize)> {
        let cube = |n: usize| Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1);
        match self {
            Config::Uniform => vec![],
            Config::OneWay(n) => vec![(None, patch_spec(n), n)],
            Config::TwoWay(n) => vec![(None, two_way_spec(n), n)],
            Config::Filtered(n) => vec![(None, two_way_spec(n).with_filter(true), n)],
            Config::Nested => {
                let inner = Dims::new(NESTED_SPAN[0] * 4 + 1, NESTED_SPAN[1] * 4 + 1, NESTED_SPAN[2] * 4 + 1);
                vec![(None, PatchSpec::new(PATCH_LO, cube(2), 2), 2), (Some(0), PatchSpec::new(NESTED_LO, inner, 2), 4)]
            }
        }
    }
    /// A rough cost per coarse step, for running the costly cases first.
    pub(super) fn cost(self) -> usize {
        let coarse = DIMS.iter().product::<usize>();
        coarse + self.patches().iter().map(|(_, p, n)| p.dims.cells() * n).sum::<usize>()
    }
}

/// The configuration whose frontier the frontier rows run at.
pub(super) const FRONTIER_BASE: Config = Config::TwoWay(2);

/// One cell of one map: a model and a configuration at (tau, u).
#[derive(Clone, Copy, Debug)]
pub(super) struct Case {
    /// The collision model.
    pub(super) model: Model,
    /// The grids.
    pub(super) config: Config,
    /// The coarse grid's relaxation time.
    pub(super) tau: f64,
    /// The inlet velocity (lattice units).
    pub(super) u: f64,
}

/// The one-way patch of ratio `n`: the paper's.
pub(super) fn patch_spec(n: usize) -> PatchSpec {
    // The one-way rows are the paper's scheme (the coarse grid is the
    // uniform run's, which the stability test relies on).
    PatchSpec::paper(PATCH_LO, Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1), n)
}

/// The same box as the project's normal patch: two-way, moments, no filter.
pub(super) fn two_way_spec(n: usize) -> PatchSpec {
    PatchSpec::new(PATCH_LO, Dims::new(PATCH_SPAN[0] * n + 1, PATCH_SPAN[1] * n + 1, PATCH_SPAN[2] * n + 1), n)
        .with_mode(InterpMode::Moments)
        .with_coupling(Coupling::TwoWay)
        .with_filter(false)
}

/// Reynolds number of the sphere, `u D / nu` with `nu = (tau - 1/2) / 3`.
pub(super) fn reynolds(tau: f64, u: f64) -> f64 {
    u * 2.0 * RADIUS / GridSpec::viscosity_from_tau(tau)
}
