//! The contexts as every method sees them: each context's `(dynamics, goal)` ids in table
//! order, and the descriptor rows a context-modulated input layer is fed.

use serde::{Deserialize, Serialize};

use crate::envs::ContextTable;

/// `(dynamics id, goal id)` of every context of `table`, in table order.
pub fn context_ids(table: &ContextTable) -> Vec<(u32, u32)> {
    table
        .contexts
        .iter()
        .map(|c| (c.dynamics as u32, c.goal as u32))
        .collect()
}

/// The descriptor of context k = (d, g) fed to the hypernetwork.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Descriptor {
    /// One-hot of the joint context id: "monolithic" conditioning, the *w/o F* path of
    /// ConTraIRL; a target pairing learns only from its own partial trajectory.
    #[default]
    Joint,
    /// `onehot(d) ⊕ onehot(g)`: factor labels, a variant that favours the baseline.
    Factors,
}

impl Descriptor {
    /// Its name in configs and report rows (`joint`, `factors`).
    pub fn key(self) -> &'static str {
        match self {
            Descriptor::Joint => "joint",
            Descriptor::Factors => "factors",
        }
    }
}

/// Descriptor rows `(M, c_dim)` of the contexts of `table` (see [`Descriptor`]).
pub fn descriptors(table: &ContextTable, kind: Descriptor) -> Vec<f32> {
    let m = table.contexts.len();
    let (nd, ng) = (table.dynamics.len(), table.goals.len());
    let dim = match kind {
        Descriptor::Joint => m,
        Descriptor::Factors => nd + ng,
    };
    let mut v = vec![0.0; m * dim];
    for (k, c) in table.contexts.iter().enumerate() {
        match kind {
            Descriptor::Joint => v[k * dim + k] = 1.0,
            Descriptor::Factors => {
                v[k * dim + c.dynamics] = 1.0;
                v[k * dim + nd + c.goal] = 1.0;
            }
        }
    }
    v
}
