//! The WGSL shaders (embedded at build time), their binding layouts and the kernel entry points.

use std::borrow::Cow;

/// One `.wgsl` file under `shaders/`: a binding layout shared by its entry points.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Shader {
    Linear,
    Elementwise,
    Optim,
    Reduce,
    Loss,
    Norm,
    NormBackward,
    Pairwise,
    Gather,
    PolicySample,
    PolicyBackward,
    Layout,
    Baselines,
    Sac,
}

impl Shader {
    pub const ALL: [Shader; 14] = [
        Shader::Linear,
        Shader::Elementwise,
        Shader::Optim,
        Shader::Reduce,
        Shader::Loss,
        Shader::Norm,
        Shader::NormBackward,
        Shader::Pairwise,
        Shader::Gather,
        Shader::PolicySample,
        Shader::PolicyBackward,
        Shader::Layout,
        Shader::Baselines,
        Shader::Sac,
    ];

    pub fn file(self) -> &'static str {
        match self {
            Shader::Linear => "linear.wgsl",
            Shader::Elementwise => "elementwise.wgsl",
            Shader::Optim => "optim.wgsl",
            Shader::Reduce => "reduce.wgsl",
            Shader::Loss => "loss.wgsl",
            Shader::Norm => "norm.wgsl",
            Shader::NormBackward => "norm_backward.wgsl",
            Shader::Pairwise => "pairwise.wgsl",
            Shader::Gather => "gather.wgsl",
            Shader::PolicySample => "policy_sample.wgsl",
            Shader::PolicyBackward => "policy_backward.wgsl",
            Shader::Layout => "layout.wgsl",
            Shader::Baselines => "baselines.wgsl",
            Shader::Sac => "sac.wgsl",
        }
    }

    /// The WGSL source (policy sampling is prefixed with the shared RNG).
    pub fn source(self) -> Cow<'static, str> {
        macro_rules! wgsl {
            ($f:literal) => {
                include_str!(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/", $f))
            };
        }
        match self {
            Shader::Linear => wgsl!("linear.wgsl").into(),
            Shader::Elementwise => wgsl!("elementwise.wgsl").into(),
            Shader::Optim => wgsl!("optim.wgsl").into(),
            Shader::Reduce => wgsl!("reduce.wgsl").into(),
            Shader::Loss => wgsl!("loss.wgsl").into(),
            Shader::Norm => wgsl!("norm.wgsl").into(),
            Shader::NormBackward => wgsl!("norm_backward.wgsl").into(),
            Shader::Pairwise => wgsl!("pairwise.wgsl").into(),
            Shader::Gather => wgsl!("gather.wgsl").into(),
            Shader::PolicySample => {
                format!("{}\n{}", wgsl!("rng.wgsl"), wgsl!("policy_sample.wgsl")).into()
            }
            Shader::PolicyBackward => wgsl!("policy_backward.wgsl").into(),
            Shader::Layout => wgsl!("layout.wgsl").into(),
            Shader::Baselines => wgsl!("baselines.wgsl").into(),
            Shader::Sac => wgsl!("sac.wgsl").into(),
        }
    }

    /// Storage bindings `1..=n` in order: `true` = read-only. Binding 0 is the uniform.
    pub fn storage(self) -> &'static [bool] {
        match self {
            Shader::Linear => &[true, true, true, false],
            Shader::Elementwise => &[true, false],
            Shader::Optim => &[false, true, false, false],
            Shader::Reduce => &[true, false],
            Shader::Loss => &[true, true, false, false],
            Shader::Norm => &[true, false, false],
            Shader::NormBackward => &[true, true, true, false],
            Shader::Pairwise => &[true, true, true, true, true, true, false, false],
            Shader::Gather => &[true, true, true, false],
            Shader::PolicySample => &[true, false, false, false, true],
            Shader::PolicyBackward => &[true, true, true, true, true, false],
            Shader::Layout => &[true, true, false, false],
            Shader::Baselines => &[true, true, true, true, false, false],
            Shader::Sac => &[true, true, true, true, true, false, false, false],
        }
    }
}

/// One compute entry point; the key of the pipeline cache.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Gemm,
    ActBackward,
    BiasGrad,
    Polyak,
    Axpy,
    SumBlocks,
    Adam,
    ReduceFinal,
    MsePartial,
    BcePartial,
    MeanPartial,
    L2Normalize,
    L2NormalizeBackward,
    RowwiseDot,
    RowwiseScale,
    PairwiseRows,
    GatherForward,
    GatherDx,
    GatherDtable,
    PolicySample,
    PolicyBackward,
    ConcatCols,
    SplitCols,
    VaeSampleKl,
    VaeSampleKlBackward,
    ClampWithMask,
    TanhSlope,
    TanhSlopeBackward,
    Mul,
    AddMul,
    Scale,
    PenaltyOuter,
    LerpRows,
    SmoothTargetActions,
    SfTdTarget,
    ExpElems,
    SacTdTarget,
    SacCriticGrad,
    SacActorGrad,
    EntropyCoefStep,
    AddHalves,
}

impl Kernel {
    /// Every kernel, in declaration order.
    pub const ALL: [Kernel; 41] = [
        Kernel::Gemm,
        Kernel::ActBackward,
        Kernel::BiasGrad,
        Kernel::Polyak,
        Kernel::Axpy,
        Kernel::SumBlocks,
        Kernel::Adam,
        Kernel::ReduceFinal,
        Kernel::MsePartial,
        Kernel::BcePartial,
        Kernel::MeanPartial,
        Kernel::L2Normalize,
        Kernel::L2NormalizeBackward,
        Kernel::RowwiseDot,
        Kernel::RowwiseScale,
        Kernel::PairwiseRows,
        Kernel::GatherForward,
        Kernel::GatherDx,
        Kernel::GatherDtable,
        Kernel::PolicySample,
        Kernel::PolicyBackward,
        Kernel::ConcatCols,
        Kernel::SplitCols,
        Kernel::VaeSampleKl,
        Kernel::VaeSampleKlBackward,
        Kernel::ClampWithMask,
        Kernel::TanhSlope,
        Kernel::TanhSlopeBackward,
        Kernel::Mul,
        Kernel::AddMul,
        Kernel::Scale,
        Kernel::PenaltyOuter,
        Kernel::LerpRows,
        Kernel::SmoothTargetActions,
        Kernel::SfTdTarget,
        Kernel::ExpElems,
        Kernel::SacTdTarget,
        Kernel::SacCriticGrad,
        Kernel::SacActorGrad,
        Kernel::EntropyCoefStep,
        Kernel::AddHalves,
    ];
}

impl Kernel {
    pub fn shader(self) -> Shader {
        match self {
            Kernel::Gemm => Shader::Linear,
            Kernel::ActBackward
            | Kernel::BiasGrad
            | Kernel::Polyak
            | Kernel::Axpy
            | Kernel::SumBlocks => Shader::Elementwise,
            Kernel::Adam => Shader::Optim,
            Kernel::ReduceFinal => Shader::Reduce,
            Kernel::MsePartial | Kernel::BcePartial | Kernel::MeanPartial => Shader::Loss,
            Kernel::L2Normalize => Shader::Norm,
            Kernel::L2NormalizeBackward | Kernel::RowwiseDot | Kernel::RowwiseScale => {
                Shader::NormBackward
            }
            Kernel::PairwiseRows => Shader::Pairwise,
            Kernel::GatherForward | Kernel::GatherDx | Kernel::GatherDtable => Shader::Gather,
            Kernel::PolicySample => Shader::PolicySample,
            Kernel::PolicyBackward => Shader::PolicyBackward,
            Kernel::ConcatCols | Kernel::SplitCols => Shader::Layout,
            Kernel::VaeSampleKl
            | Kernel::VaeSampleKlBackward
            | Kernel::ClampWithMask
            | Kernel::TanhSlope
            | Kernel::TanhSlopeBackward
            | Kernel::Mul
            | Kernel::AddMul
            | Kernel::Scale
            | Kernel::PenaltyOuter
            | Kernel::LerpRows
            | Kernel::SmoothTargetActions
            | Kernel::SfTdTarget => Shader::Baselines,
            Kernel::ExpElems
            | Kernel::SacTdTarget
            | Kernel::SacCriticGrad
            | Kernel::SacActorGrad
            | Kernel::EntropyCoefStep
            | Kernel::AddHalves => Shader::Sac,
        }
    }

    pub fn entry(self) -> &'static str {
        match self {
            Kernel::Gemm => "gemm",
            Kernel::ActBackward => "act_backward",
            Kernel::BiasGrad => "bias_grad",
            Kernel::Polyak => "polyak",
            Kernel::Axpy => "axpy",
            Kernel::SumBlocks => "sum_blocks",
            Kernel::Adam => "adam",
            Kernel::ReduceFinal => "reduce_final",
            Kernel::MsePartial => "mse_partial",
            Kernel::BcePartial => "bce_partial",
            Kernel::MeanPartial => "mean_partial",
            Kernel::L2Normalize => "l2_normalize",
            Kernel::L2NormalizeBackward => "l2_normalize_backward",
            Kernel::RowwiseDot => "rowwise_dot",
            Kernel::RowwiseScale => "rowwise_scale",
            Kernel::PairwiseRows => "pairwise_rows",
            Kernel::GatherForward => "gather_forward",
            Kernel::GatherDx => "gather_dx",
            Kernel::GatherDtable => "gather_dtable",
            Kernel::PolicySample => "policy_sample",
            Kernel::PolicyBackward => "policy_backward",
            Kernel::ConcatCols => "concat_cols",
            Kernel::SplitCols => "split_cols",
            Kernel::VaeSampleKl => "vae_sample_kl",
            Kernel::VaeSampleKlBackward => "vae_sample_kl_backward",
            Kernel::ClampWithMask => "clamp_with_mask",
            Kernel::TanhSlope => "tanh_slope",
            Kernel::TanhSlopeBackward => "tanh_slope_backward",
            Kernel::Mul => "mul",
            Kernel::AddMul => "add_mul",
            Kernel::Scale => "scale",
            Kernel::PenaltyOuter => "penalty_outer",
            Kernel::LerpRows => "lerp_rows",
            Kernel::SmoothTargetActions => "smooth_target_actions",
            Kernel::SfTdTarget => "sf_td_target",
            Kernel::ExpElems => "exp_elems",
            Kernel::SacTdTarget => "sac_td_target",
            Kernel::SacCriticGrad => "sac_critic_grad",
            Kernel::SacActorGrad => "sac_actor_grad",
            Kernel::EntropyCoefStep => "entropy_coef_step",
            Kernel::AddHalves => "add_halves",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shader parses and validates with naga, no GPU needed, and declares exactly the
    /// bindings the Rust side binds.
    #[test]
    fn every_shader_validates_with_naga() {
        for shader in Shader::ALL {
            let src = shader.source();
            let module = naga::front::wgsl::parse_str(&src)
                .unwrap_or_else(|e| panic!("{}: {}", shader.file(), e.emit_to_string(&src)));
            let mut validator = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            );
            validator
                .validate(&module)
                .unwrap_or_else(|e| panic!("{}: {}", shader.file(), e.emit_to_string(&src)));
            let mut bindings: Vec<u32> = module
                .global_variables
                .iter()
                .filter_map(|(_, g)| g.binding.as_ref().map(|b| b.binding))
                .collect();
            bindings.sort_unstable();
            let want: Vec<u32> = (0..=shader.storage().len() as u32).collect();
            assert_eq!(bindings, want, "{}: bindings", shader.file());
        }
    }

    #[test]
    fn every_kernel_entry_exists() {
        for k in Kernel::ALL {
            let src = k.shader().source();
            let module = naga::front::wgsl::parse_str(&src).unwrap();
            assert!(
                module.entry_points.iter().any(|e| e.name == k.entry()),
                "{:?}: no entry `{}` in {}",
                k,
                k.entry(),
                k.shader().file()
            );
        }
    }
}
