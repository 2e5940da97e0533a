//! Factorized contexts c = (d, g) (paper Sec. 3.1): dynamics and goal factors and the
//! source/target split, read from `assets/contexts/<env>.toml`.

use super::{assets, EnvKind};
use serde::Deserialize;
use std::path::Path;

/// Which part of the paper's protocol a context belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Full expert trajectories are available.
    Source,
    /// Only a fixed fraction of one expert trajectory is available; evaluation target.
    Target,
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Split::Source => "source",
            Split::Target => "target",
        })
    }
}

/// A dynamics factor value d: which joints lose their actuators.
#[derive(Clone, Debug, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct DynamicsFactor {
    pub name: String,
    pub label: String,
    /// Joints whose actuators are disabled (controls held at 0). Empty = full functionality.
    pub disabled_joints: Vec<String>,
}

/// A goal factor value g: which way to move, and at which speed if any.
#[derive(Clone, Debug, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct GoalFactor {
    pub name: String,
    pub label: String,
    /// Unit direction in the xy plane along which velocity is rewarded.
    pub direction: [f64; 2],
    /// When set, the forward term tracks this speed: v* − |v − v*| (m/s).
    pub target_speed: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ContextRow {
    dynamics: String,
    goal: String,
    split: Split,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ContextFile {
    env: String,
    dynamics: Vec<DynamicsFactor>,
    goals: Vec<GoalFactor>,
    contexts: Vec<ContextRow>,
}

/// One context: a (dynamics, goal) pairing with a stable name and its split.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Context {
    /// Index in the table (stable: the file's row order).
    pub id: usize,
    /// `<env>/<dynamics>/<goal>`, e.g. `halfcheetah/front-leg/walk-forward`.
    pub name: String,
    /// Index into `ContextTable::dynamics`.
    pub dynamics: usize,
    /// Index into `ContextTable::goals`.
    pub goal: usize,
    pub split: Split,
}

/// Errors in a context table or a context name.
#[derive(Debug, thiserror::Error)]
pub enum ContextError {
    #[error("{source_name}: {message}")]
    Invalid {
        source_name: String,
        message: String,
    },
    #[error("cannot read context file {path}: {err}")]
    Io { path: String, err: std::io::Error },
    #[error("unknown context `{given}` for {env}; valid contexts:\n  {}", valid.join("\n  "))]
    Unknown {
        given: String,
        env: EnvKind,
        valid: Vec<String>,
    },
    #[error("{env} has no context table (it is not one of the paper's environments)")]
    NoTable { env: EnvKind },
}

/// All factors and contexts of one environment.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ContextTable {
    pub env: EnvKind,
    pub dynamics: Vec<DynamicsFactor>,
    pub goals: Vec<GoalFactor>,
    pub contexts: Vec<Context>,
}

impl ContextTable {
    /// The table shipped in `assets/contexts/` for `env`.
    pub fn builtin(env: EnvKind) -> Result<Self, ContextError> {
        let text = assets::context_table(env).ok_or(ContextError::NoTable { env })?;
        Self::parse(text, &format!("assets/contexts/{}.toml", env.short_name()))
    }

    /// Reads and validates a context table file.
    pub fn from_file(path: &Path) -> Result<Self, ContextError> {
        let text = std::fs::read_to_string(path).map_err(|err| ContextError::Io {
            path: path.display().to_string(),
            err,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses and validates a context table (`source_name` appears in errors).
    pub fn parse(text: &str, source_name: &str) -> Result<Self, ContextError> {
        let invalid = |message: String| ContextError::Invalid {
            source_name: source_name.to_string(),
            message,
        };
        let file: ContextFile = toml::from_str(text).map_err(|e| invalid(e.to_string()))?;
        let env: EnvKind = file
            .env
            .parse()
            .map_err(|e: super::UnknownEnv| invalid(e.to_string()))?;
        check_unique(
            file.dynamics.iter().map(|d| d.name.as_str()),
            "dynamics factor",
        )
        .map_err(invalid)?;
        check_unique(file.goals.iter().map(|g| g.name.as_str()), "goal factor").map_err(invalid)?;
        for g in &file.goals {
            let norm = (g.direction[0].powi(2) + g.direction[1].powi(2)).sqrt();
            if (norm - 1.0).abs() > 1e-9 {
                return Err(invalid(format!(
                    "goal `{}`: direction must be a unit vector, got {:?}",
                    g.name, g.direction
                )));
            }
            if env != EnvKind::Ant && g.direction[1] != 0.0 {
                return Err(invalid(format!(
                    "goal `{}`: {env} moves along x only; direction must be [±1, 0]",
                    g.name
                )));
            }
            if let Some(v) = g.target_speed {
                if !(v.is_finite() && v > 0.0) {
                    return Err(invalid(format!(
                        "goal `{}`: target_speed must be a positive number, got {v}",
                        g.name
                    )));
                }
            }
        }
        let mut contexts = Vec::with_capacity(file.contexts.len());
        for (id, row) in file.contexts.iter().enumerate() {
            let find = |names: Vec<&str>, want: &str, what: &str| {
                names.iter().position(|n| *n == want).ok_or_else(|| {
                    invalid(format!(
                        "context #{}: unknown {what} `{want}`; defined: {}",
                        id + 1,
                        names.join(", ")
                    ))
                })
            };
            let dynamics = find(
                file.dynamics.iter().map(|d| d.name.as_str()).collect(),
                &row.dynamics,
                "dynamics factor",
            )?;
            let goal = find(
                file.goals.iter().map(|g| g.name.as_str()).collect(),
                &row.goal,
                "goal factor",
            )?;
            let name = format!("{}/{}/{}", env.short_name(), row.dynamics, row.goal);
            if contexts.iter().any(|c: &Context| c.name == name) {
                return Err(invalid(format!("context `{name}` is listed twice")));
            }
            contexts.push(Context {
                id,
                name,
                dynamics,
                goal,
                split: row.split,
            });
        }
        if contexts.is_empty() {
            return Err(invalid("no [[contexts]] rows".into()));
        }
        Ok(ContextTable {
            env,
            dynamics: file.dynamics,
            goals: file.goals,
            contexts,
        })
    }

    /// Looks a context up by full name (`halfcheetah/front-leg/walk-forward`) or by
    /// `dynamics/goal`; an unknown name lists the valid ones.
    pub fn find(&self, name: &str) -> Result<&Context, ContextError> {
        let full = if name.matches('/').count() == 1 {
            format!("{}/{name}", self.env.short_name())
        } else {
            name.to_string()
        };
        self.contexts
            .iter()
            .find(|c| c.name == full)
            .ok_or_else(|| ContextError::Unknown {
                given: name.to_string(),
                env: self.env,
                valid: self.contexts.iter().map(|c| c.name.clone()).collect(),
            })
    }

    /// Contexts of one split, in table order.
    pub fn of_split(&self, split: Split) -> impl Iterator<Item = &Context> {
        self.contexts.iter().filter(move |c| c.split == split)
    }

    pub fn dynamics_of(&self, c: &Context) -> &DynamicsFactor {
        &self.dynamics[c.dynamics]
    }

    pub fn goal_of(&self, c: &Context) -> &GoalFactor {
        &self.goals[c.goal]
    }
}

fn check_unique<'a>(names: impl Iterator<Item = &'a str>, what: &str) -> Result<(), String> {
    let mut seen = std::collections::HashSet::new();
    for n in names {
        if !seen.insert(n) {
            return Err(format!("{what} `{n}` is defined twice"));
        }
    }
    Ok(())
}
