//! The uniform of every shader (binding 0: the shape metadata of one dispatch) as a
//! `#[repr(C)]` struct, field for field the WGSL struct of the same name; a test checks the
//! names, the offsets and the size against naga's layout of the shader.

use super::kernels::Shader;

/// A shader's binding-0 struct, uploaded as its bytes.
pub(crate) trait Uniform: bytemuck::Pod {
    /// The shader that declares it.
    const SHADER: Shader;
    /// The WGSL struct's name (for the layout test).
    #[cfg(test)]
    const WGSL: &'static str;
    /// Every field's name and byte offset, in order (for the layout test).
    #[cfg(test)]
    fn fields() -> Vec<(&'static str, usize)>;
}

/// A uniform struct: the same fields as the WGSL struct `$name` of `Shader::$shader`.
macro_rules! uniform {
    ($(#[$doc:meta])* $name:ident in $shader:ident { $($field:ident: $ty:ty,)* }) => {
        $(#[$doc])*
        #[repr(C)]
        #[derive(Clone, Copy, Debug, Default, bytemuck::Pod, bytemuck::Zeroable)]
        pub(crate) struct $name {
            $(pub $field: $ty,)*
        }

        impl Uniform for $name {
            const SHADER: Shader = Shader::$shader;
            #[cfg(test)]
            const WGSL: &'static str = stringify!($name);
            #[cfg(test)]
            fn fields() -> Vec<(&'static str, usize)> {
                vec![$((stringify!($field), std::mem::offset_of!($name, $field)),)*]
            }
        }
    };
}

uniform! {
    /// Strided batched GEMM `C = act(A B + bias)` (`linear.wgsl`).
    Gemm in Linear {
        rows: u32, cols: u32, depth: u32, act: u32,
        a_off: u32, a_si: u32, a_sp: u32, a_sm: u32,
        b_off: u32, b_sp: u32, b_sj: u32, b_sm: u32,
        c_off: u32, bias_off: u32, has_bias: u32, accumulate: u32,
    }
}

uniform! {
    /// Activation backward, bias gradient, Polyak, axpy, block sums (`elementwise.wgsl`).
    Elem in Elementwise {
        n: u32, act: u32, rows: u32, cols: u32,
        models: u32, dst_off: u32, tau: f32, _pad: u32,
    }
}

uniform! {
    /// One AdamW step (`optim.wgsl`).
    Adam in Optim {
        n: u32, _p0: u32, _p1: u32, _p2: u32,
        lr: f32, beta1: f32, beta2: f32, eps: f32,
        weight_decay: f32, c1: f32, c2: f32, _p3: u32,
    }
}

uniform! {
    /// `dst[out_at + m] = scale · Σ` of each model's partial sums (`reduce.wgsl`).
    Red in Reduce {
        n: u32, out_at: u32, scale: f32, _pad: u32,
    }
}

uniform! {
    /// Partial sums of the per-model losses (`loss.wgsl`).
    Loss in Loss {
        n: u32, _p0: u32, _p1: u32, _p2: u32,
    }
}

uniform! {
    /// Row-wise L2 normalisation (`norm.wgsl`).
    Norm in Norm {
        rows: u32, dim: u32, _p0: u32, _p1: u32,
    }
}

uniform! {
    /// Its backward and the row-wise dot products (`norm_backward.wgsl`).
    NormB in NormBackward {
        rows: u32, dim: u32, _p0: u32, _p1: u32,
    }
}

uniform! {
    /// One pass of the fused pairwise margin loss (`pairwise.wgsl`).
    Pair in Pairwise {
        n_rows: u32, n_cols: u32, dim: u32, mode: u32,
        delta: f32, diff: f32, hi: f32, drop: f32,
        col_chunk: u32, write_loss: u32, margin: f32, _pad: u32,
    }
}

uniform! {
    /// Context-gathered linear layers (`gather.wgsl`).
    Gather in Gather {
        n: u32, inp: u32, outp: u32, groups: u32,
        act: u32, _p0: u32, _p1: u32, _p2: u32,
    }
}

uniform! {
    /// Squashed-Gaussian action sampling (`policy_sample.wgsl`).
    Policy in PolicySample {
        rows: u32, act_dim: u32, batch: u32, counter: u32,
        deterministic: u32, _p0: u32, _p1: u32, _p2: u32,
    }
}

uniform! {
    /// Its backward (`policy_backward.wgsl`).
    PolicyB in PolicyBackward {
        rows: u32, act_dim: u32, _p0: u32, _p1: u32,
    }
}

uniform! {
    /// Column concatenation and its split (`layout.wgsl`).
    Layout in Layout {
        rows: u32, da: u32, db: u32, _pad: u32,
    }
}

uniform! {
    /// The baselines' elementwise pieces (`baselines.wgsl`): `n` elements or `rows × dim`,
    /// a scalar (`w_kl`, α, σ or the penalty weight) and a bound (a clamp).
    Base in Baselines {
        n: u32, rows: u32, dim: u32, _p0: u32,
        scale: f32, bound: f32, _p1: f32, _p2: f32,
    }
}

uniform! {
    /// SAC's per-update pieces (`sac.wgsl`): M agents × B transitions, `n` elements, Adam's
    /// step, γ, the learning rate and the target entropy.
    Sac in Sac {
        models: u32, batch: u32, n: u32, step: u32,
        gamma: f32, lr: f32, target_entropy: f32, _p0: f32,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `P`'s fields and size equal those of the WGSL struct bound at binding 0 of its shader,
    /// as naga lays it out. Returns that shader.
    fn check<P: Uniform>() -> Shader {
        let shader = P::SHADER;
        let src = shader.source();
        let module = naga::front::wgsl::parse_str(&src).unwrap();
        let uniform = module
            .global_variables
            .iter()
            .find(|(_, g)| g.binding.as_ref().is_some_and(|b| b.binding == 0))
            .map(|(_, g)| g.ty)
            .unwrap_or_else(|| panic!("{}: no binding 0", shader.file()));
        let ty = &module.types[uniform];
        assert_eq!(ty.name.as_deref(), Some(P::WGSL), "{}", shader.file());
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{}: binding 0 is not a struct", shader.file());
        };
        let wgsl: Vec<(&str, usize)> = members
            .iter()
            .map(|m| (m.name.as_deref().unwrap_or("?"), m.offset as usize))
            .collect();
        assert_eq!(P::fields(), wgsl, "{}: {} fields", shader.file(), P::WGSL);
        assert_eq!(
            std::mem::size_of::<P>(),
            *span as usize,
            "{}: {} size",
            shader.file(),
            P::WGSL
        );
        assert!(std::mem::size_of::<P>() <= super::super::recorder::SLOT as usize);
        shader
    }

    /// [`check`] of every uniform; the shaders they belong to.
    fn check_every_uniform() -> [Shader; 14] {
        [
            check::<Gemm>(),
            check::<Elem>(),
            check::<Adam>(),
            check::<Red>(),
            check::<Loss>(),
            check::<Norm>(),
            check::<NormB>(),
            check::<Pair>(),
            check::<Gather>(),
            check::<Policy>(),
            check::<PolicyB>(),
            check::<Layout>(),
            check::<Base>(),
            check::<Sac>(),
        ]
    }

    #[test]
    fn every_uniform_matches_its_wgsl_struct() {
        check_every_uniform();
    }

    /// Every shader has one uniform struct, and [`check_every_uniform`] covers each.
    #[test]
    fn every_shader_has_a_checked_uniform() {
        let covered = check_every_uniform();
        for shader in Shader::ALL {
            assert!(covered.contains(&shader), "{}: no uniform", shader.file());
        }
    }
}
