//! A sweep's grid file and its expansion: what every run shares (`[base]`, `[set]`), the
//! axes whose combinations are the runs (`[axes]`), and one [`PlannedRun`] per combination,
//! named from its coordinates and resolved to the config its `train` will run with.
//!
//! ```toml
//! [base]                       # train's flags, shared by every run (all optional)
//! env = "halfcheetah"          # default swimmer
//! method = "contrairl"         # default contrairl
//! preset = "quick"             # default quick
//! demos = "assets/demos/halfcheetah"   # default assets/demos/<env>
//! config = "experiments/joint/strided.toml"   # a config file under [set] and the axes
//! device = "cpu"               # default auto
//!
//! [set]                        # config keys every run sets
//! run.epochs = 20
//!
//! [axes]                       # one run per combination; every axis is in every run's name
//! method = ["contrairl", "c-airl", "trairl", "sfm"]
//! seed = [0, 1, 2]             # short for run.seed (also epochs, target_fraction, label_noise)
//! "encoder.joint_weight" = [0.0, 1.0]
//! ```
//!
//! A `variant` axis names bundles of a method and config keys defined under `[variants]`
//! (an ablation is a variant of `contrairl`), so one grid can hold a whole methods table:
//!
//! ```toml
//! [axes]
//! variant = ["contrairl", "wo-f", "sfm"]
//! seed = [0, 1, 2]
//! [variants.contrairl]
//! method = "contrairl"
//! [variants.wo-f]              # run names: wo-f_seed-0, …
//! method = "contrairl"
//! encoder.factorized = false
//! [variants.sfm]
//! method = "sfm"
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::envs::EnvKind;
use crate::irl::config::TrainConfig;
use crate::irl::method::Method;

/// Axis names that stand for a `run.*` key.
const RUN_ALIASES: [&str; 4] = ["seed", "epochs", "target_fraction", "label_noise"];

#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct GridFile {
    #[serde(default)]
    base: Base,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    axes: toml::Table,
    #[serde(default)]
    variants: toml::Table,
}

/// `[base]`: the `train` flags every run shares.
#[derive(Deserialize, Debug, Default, Clone)]
#[serde(deny_unknown_fields)]
pub struct Base {
    pub env: Option<String>,
    pub method: Option<Method>,
    pub preset: Option<String>,
    pub demos: Option<PathBuf>,
    pub contexts: Option<PathBuf>,
    pub config: Option<PathBuf>,
    pub device: Option<String>,
}

/// What an axis varies.
#[derive(Clone, Debug, PartialEq)]
pub enum AxisKey {
    /// Names of `[variants]` entries.
    Variant,
    Method,
    Env,
    /// A dotted config key, e.g. `run.seed`.
    Config(String),
}

/// One axis: a key and the values it takes, in the file's order.
#[derive(Clone, Debug)]
pub struct Axis {
    pub key: AxisKey,
    /// The name the run names use (`method`, `env`, or the config key's last part, the
    /// whole key where two axes share a last part).
    pub label: String,
    pub values: Vec<toml::Value>,
}

/// One `[variants.<name>]` entry: a method (optional) and config keys, set together.
#[derive(Clone, Debug)]
pub struct Variant {
    pub name: String,
    pub method: Option<Method>,
    /// Its config keys, flattened to dotted keys.
    pub set: Vec<(String, toml::Value)>,
}

/// A parsed grid file.
#[derive(Clone, Debug)]
pub struct Grid {
    /// The file it was read from (in messages).
    pub source: String,
    pub base: Base,
    /// `[set]`, flattened to dotted keys.
    pub set: Vec<(String, toml::Value)>,
    /// `variant` first, then `method`, then `env`, then the config keys in sorted order.
    pub axes: Vec<Axis>,
    pub variants: Vec<Variant>,
}

/// One run of the grid.
#[derive(Clone, Debug)]
pub struct PlannedRun {
    /// Directory name under the sweep's output, from the coordinates (e.g. `c-airl_seed-1`).
    pub name: String,
    /// `(axis label, value)` of each axis.
    pub coords: Vec<(String, String)>,
    pub method: Method,
    pub env: String,
    pub demos: PathBuf,
    pub contexts: Option<PathBuf>,
    pub preset: String,
    pub device: String,
    /// The config file its `train` reads (`[base] config` under `[set]` under the axes).
    pub overrides: toml::Table,
    /// The config it resolves to (validated; the method's section added as `train` does).
    pub config: TrainConfig,
}

impl Grid {
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read the grid {}: {e}", path.display()))?;
        Self::parse(&text, &path.display().to_string())
    }

    pub fn parse(text: &str, source: &str) -> anyhow::Result<Self> {
        let file: GridFile = toml::from_str(text)
            .map_err(|e| anyhow::anyhow!("{source}: {}", e.message().trim()))?;
        let mut set = Vec::new();
        flatten(&file.set, "", &mut set);
        let mut raw = Vec::new();
        flatten(&file.axes, "", &mut raw);
        let mut axes = Vec::new();
        for (key, value) in raw {
            let key = match key.as_str() {
                "variant" => AxisKey::Variant,
                "method" => AxisKey::Method,
                "env" => AxisKey::Env,
                k if RUN_ALIASES.contains(&k) => AxisKey::Config(format!("run.{k}")),
                k if k.contains('.') => AxisKey::Config(k.to_string()),
                k => anyhow::bail!(
                    "{source}: unknown axis `{k}`: an axis is `variant`, `method`, `env`, one of {} (for run.*), or a dotted config key such as `encoder.joint_weight`",
                    RUN_ALIASES.join(", ")
                ),
            };
            let values = match value {
                toml::Value::Array(v) if !v.is_empty() => v,
                toml::Value::Array(_) => {
                    anyhow::bail!("{source}: axis `{}` has no values", key_text(&key))
                }
                other => anyhow::bail!(
                    "{source}: axis `{}` must be a list of values (e.g. [0, 1, 2]), not {other}; a value every run shares goes under [set]",
                    key_text(&key)
                ),
            };
            anyhow::ensure!(
                !axes.iter().any(|a: &Axis| a.key == key),
                "{source}: axis `{}` is given twice",
                key_text(&key)
            );
            axes.push(Axis {
                label: String::new(),
                key,
                values,
            });
        }
        axes.sort_by_key(|a| match &a.key {
            AxisKey::Variant => (0, String::new()),
            AxisKey::Method => (1, String::new()),
            AxisKey::Env => (2, String::new()),
            AxisKey::Config(k) => (3, k.clone()),
        });
        label_axes(&mut axes);
        for (key, _) in &set {
            if axes.iter().any(|a| a.key == AxisKey::Config(key.clone())) {
                anyhow::bail!("{source}: `{key}` is both under [set] and an axis; keep one");
            }
        }
        let variants = parse_variants(&file.variants, source)?;
        check_variants(&variants, &axes, &set, source)?;
        Ok(Self {
            source: source.to_string(),
            base: file.base,
            set,
            axes,
            variants,
        })
    }

    /// Every combination of the axes (the first axis varies slowest), resolved and
    /// validated; an error names the run and the key at fault before anything runs.
    pub fn expand(&self) -> anyhow::Result<Vec<PlannedRun>> {
        let base_overrides = match &self.base.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| {
                    anyhow::anyhow!(
                        "{}: cannot read [base] config {}: {e}",
                        self.source,
                        p.display()
                    )
                })?;
                toml::from_str::<toml::Table>(&text)
                    .map_err(|e| anyhow::anyhow!("{}: {}", p.display(), e.message().trim()))?
            }
            None => toml::Table::new(),
        };
        let total: usize = self.axes.iter().map(|a| a.values.len()).product();
        let mut runs = Vec::with_capacity(total);
        for i in 0..total {
            // mixed-radix digits of i, the last axis fastest
            let mut rem = i;
            let mut pick = vec![0; self.axes.len()];
            for (a, axis) in self.axes.iter().enumerate().rev() {
                pick[a] = rem % axis.values.len();
                rem /= axis.values.len();
            }
            runs.push(self.plan(&base_overrides, &pick)?);
        }
        let mut names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        names.sort_unstable();
        if let Some(w) = names.windows(2).find(|w| w[0] == w[1]) {
            anyhow::bail!(
                "{}: two runs are both named `{}` (an axis repeats a value, or two values differ only in characters a directory name cannot hold); make the values distinct",
                self.source,
                w[0]
            );
        }
        Ok(runs)
    }

    fn plan(&self, base_overrides: &toml::Table, pick: &[usize]) -> anyhow::Result<PlannedRun> {
        let mut method = self.base.method.unwrap_or_default();
        let mut env = self.base.env.clone().unwrap_or_else(|| "swimmer".into());
        let mut overrides = base_overrides.clone();
        for (k, v) in &self.set {
            set_dotted(&mut overrides, k, v.clone());
        }
        let mut coords = Vec::new();
        let mut name_parts = Vec::new();
        for (axis, &j) in self.axes.iter().zip(pick) {
            let value = &axis.values[j];
            let text = value_text(value);
            match &axis.key {
                AxisKey::Variant => {
                    let v = self
                        .variants
                        .iter()
                        .find(|v| value.as_str() == Some(v.name.as_str()))
                        .expect("variant axis values checked at parse");
                    if let Some(m) = v.method {
                        method = m;
                    }
                    for (k, val) in &v.set {
                        set_dotted(&mut overrides, k, val.clone());
                    }
                    name_parts.push(sanitize(&text));
                }
                AxisKey::Method => {
                    let s = value.as_str().ok_or_else(|| {
                        anyhow::anyhow!("{}: method values are strings, not {value}", self.source)
                    })?;
                    method = s
                        .parse()
                        .map_err(|e| anyhow::anyhow!("{}: {e}", self.source))?;
                    name_parts.push(sanitize(&text));
                }
                AxisKey::Env => {
                    env = value
                        .as_str()
                        .ok_or_else(|| {
                            anyhow::anyhow!("{}: env values are strings, not {value}", self.source)
                        })?
                        .to_string();
                    name_parts.push(sanitize(&text));
                }
                AxisKey::Config(k) => {
                    set_dotted(&mut overrides, k, value.clone());
                    name_parts.push(format!("{}-{}", sanitize(&axis.label), sanitize(&text)));
                }
            }
            coords.push((axis.label.clone(), text));
        }
        let name = if name_parts.is_empty() {
            "run".to_string()
        } else {
            name_parts.join("_")
        };
        let kind: EnvKind = env
            .parse()
            .map_err(|e| anyhow::anyhow!("{}: run {name}: {e}", self.source))?;
        let preset = self.base.preset.clone().unwrap_or_else(|| "quick".into());
        let text = toml::to_string(&overrides)?;
        let mut config =
            TrainConfig::from_file_over(&text, &format!("{}: run {name}", self.source), &preset)?;
        crate::irl::registry::add_method_section(&mut config, method);
        config
            .validate()
            .map_err(|e| anyhow::anyhow!("{}: run {name}: {e}", self.source))?;
        let env = kind.to_string();
        Ok(PlannedRun {
            demos: self
                .base
                .demos
                .clone()
                .unwrap_or_else(|| PathBuf::from(format!("assets/demos/{env}"))),
            contexts: self.base.contexts.clone(),
            device: self.base.device.clone().unwrap_or_else(|| "auto".into()),
            name,
            coords,
            method,
            env,
            preset,
            overrides,
            config,
        })
    }
}

/// `[variants.<name>]` tables: `method` (a method's name) and config keys.
fn parse_variants(t: &toml::Table, source: &str) -> anyhow::Result<Vec<Variant>> {
    let mut out = Vec::new();
    for (name, body) in t {
        let toml::Value::Table(body) = body else {
            anyhow::bail!(
                "{source}: variant `{name}` must be a table ([variants.{name}] with `method` and config keys), not {body}"
            );
        };
        let mut set = Vec::new();
        let mut method = None;
        for (k, v) in body {
            if k == "method" {
                let s = v.as_str().ok_or_else(|| {
                    anyhow::anyhow!("{source}: variant `{name}`: method is a string, not {v}")
                })?;
                method = Some(
                    s.parse()
                        .map_err(|e| anyhow::anyhow!("{source}: variant `{name}`: {e}"))?,
                );
            } else {
                let mut one = toml::Table::new();
                one.insert(k.clone(), v.clone());
                flatten(&one, "", &mut set);
            }
        }
        out.push(Variant {
            name: name.clone(),
            method,
            set,
        });
    }
    Ok(out)
}

/// Variants and axes agree: every `variant` value is defined, every definition is used, and
/// no key is set both by a variant and by `[set]`, an axis, or a method axis.
fn check_variants(
    variants: &[Variant],
    axes: &[Axis],
    set: &[(String, toml::Value)],
    source: &str,
) -> anyhow::Result<()> {
    let Some(axis) = axes.iter().find(|a| a.key == AxisKey::Variant) else {
        anyhow::ensure!(
            variants.is_empty(),
            "{source}: [variants] are defined but no `variant` axis uses them; add `variant = [...]` under [axes]"
        );
        return Ok(());
    };
    let known: Vec<&str> = variants.iter().map(|v| v.name.as_str()).collect();
    for value in &axis.values {
        let name = value.as_str().ok_or_else(|| {
            anyhow::anyhow!("{source}: variant values are names of [variants] tables, not {value}")
        })?;
        anyhow::ensure!(
            known.contains(&name),
            "{source}: variant `{name}` is not defined; defined under [variants]: {}",
            if known.is_empty() {
                "none".to_string()
            } else {
                known.join(", ")
            }
        );
    }
    let method_axis = axes.iter().any(|a| a.key == AxisKey::Method);
    for v in variants {
        anyhow::ensure!(
            !(method_axis && v.method.is_some()),
            "{source}: variant `{}` sets the method and there is a `method` axis; keep one",
            v.name
        );
        for (k, _) in &v.set {
            anyhow::ensure!(
                !set.iter().any(|(s, _)| s == k),
                "{source}: `{k}` is set both by variant `{}` and under [set]; keep one",
                v.name
            );
            anyhow::ensure!(
                !axes.iter().any(|a| a.key == AxisKey::Config(k.clone())),
                "{source}: `{k}` is set both by variant `{}` and by an axis; keep one",
                v.name
            );
        }
    }
    Ok(())
}

fn key_text(k: &AxisKey) -> String {
    match k {
        AxisKey::Variant => "variant".into(),
        AxisKey::Method => "method".into(),
        AxisKey::Env => "env".into(),
        AxisKey::Config(k) => k.clone(),
    }
}

/// Labels: the config key's last part, or the whole key where two axes share a last part.
fn label_axes(axes: &mut [Axis]) {
    let last = |k: &AxisKey| key_text(k).rsplit('.').next().unwrap_or("").to_string();
    let lasts: Vec<String> = axes.iter().map(|a| last(&a.key)).collect();
    for (i, a) in axes.iter_mut().enumerate() {
        let shared = lasts.iter().filter(|l| **l == lasts[i]).count() > 1;
        a.label = if shared {
            key_text(&a.key)
        } else {
            lasts[i].clone()
        };
    }
}

/// Tables walked down to their leaves, as dotted keys (`[set] run.epochs = 20` and
/// `[set] "run.epochs" = 20` are the same key).
fn flatten(t: &toml::Table, prefix: &str, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => flatten(sub, &key, out),
            v => out.push((key, v.clone())),
        }
    }
}

/// Sets `a.b.c = v` in nested tables, creating them.
fn set_dotted(t: &mut toml::Table, key: &str, v: toml::Value) {
    let mut parts: Vec<&str> = key.split('.').collect();
    let leaf = parts.pop().expect("a key has a part");
    let mut cur = t;
    for p in parts {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if !entry.is_table() {
            *entry = toml::Value::Table(toml::Table::new());
        }
        cur = entry.as_table_mut().expect("made a table");
    }
    cur.insert(leaf.to_string(), v);
}

/// A value as it appears in a run's name and coordinates: strings bare, numbers as TOML
/// writes them, arrays joined by `x` (`[64, 64]` → `64x64`).
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(a) => a.iter().map(value_text).collect::<Vec<_>>().join("x"),
        other => other.to_string(),
    }
}

/// Characters a directory name keeps: letters, digits, `.`, `-`, `+`; anything else `_`.
fn sanitize(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | '+') {
                c
            } else {
                '_'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GRID: &str = r#"
[base]
env = "swimmer"
[set]
run.epochs = 3
[axes]
seed = [0, 1]
method = ["contrairl", "c-airl"]
"run.target_fraction" = [0.2, 0.05]
"#;

    #[test]
    fn axes_expand_to_named_resolved_runs() {
        let g = Grid::parse(GRID, "grid.toml").unwrap();
        let runs = g.expand().unwrap();
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "contrairl_seed-0_target_fraction-0.2",
                "contrairl_seed-0_target_fraction-0.05",
                "contrairl_seed-1_target_fraction-0.2",
                "contrairl_seed-1_target_fraction-0.05",
                "c-airl_seed-0_target_fraction-0.2",
                "c-airl_seed-0_target_fraction-0.05",
                "c-airl_seed-1_target_fraction-0.2",
                "c-airl_seed-1_target_fraction-0.05",
            ]
        );
        let r = &runs[6];
        assert_eq!(r.method, Method::CAirl);
        assert_eq!(r.config.run.seed, 1);
        assert_eq!(r.config.run.epochs, 3);
        assert_eq!(r.config.run.target_fraction, 0.2);
        assert!(
            r.config.c_airl.is_some(),
            "the method's section is recorded"
        );
        assert_eq!(r.demos, PathBuf::from("assets/demos/swimmer"));
        assert_eq!(r.coords[0], ("method".to_string(), "c-airl".to_string()));
    }

    /// Every shipped grid (`experiments/sweeps/*.toml`, the commands of docs/experiments/) expands.
    #[test]
    fn every_shipped_grid_expands() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/sweeps");
        let mut grids = 0;
        for f in std::fs::read_dir(&root).unwrap() {
            let path = f.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let runs = Grid::read(&path)
                    .and_then(|g| g.expand())
                    .unwrap_or_else(|e| panic!("{e:#}"));
                assert!(!runs.is_empty(), "{}", path.display());
                grids += 1;
            }
        }
        assert!(grids >= 2, "{grids} grids");
    }

    #[test]
    fn shared_last_parts_name_the_whole_key() {
        let g = Grid::parse(
            "[axes]\n\"encoder.dynamics.bandwidth\" = [1.0]\n\"encoder.goal.bandwidth\" = [0.5]\n",
            "g",
        )
        .unwrap();
        let runs = g.expand().unwrap();
        assert_eq!(
            runs[0].name,
            "encoder.dynamics.bandwidth-1.0_encoder.goal.bandwidth-0.5"
        );
    }

    #[test]
    fn bad_grids_say_what_is_wrong() {
        let err = |text: &str| match Grid::parse(text, "g.toml").and_then(|g| g.expand()) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => format!("{e:#}"),
        };
        let e = err("[axes]\nsed = [0]\n");
        assert!(e.contains("unknown axis `sed`"), "{e}");
        let e = err("[axes]\nseed = 3\n");
        assert!(e.contains("must be a list"), "{e}");
        let e = err("[axes]\nseed = []\n");
        assert!(e.contains("no values"), "{e}");
        let e = err("[set]\nrun.seed = 1\n[axes]\nseed = [0]\n");
        assert!(e.contains("both under [set] and an axis"), "{e}");
        let e = err("[axes]\nmethod = [\"airl\"]\n");
        assert!(e.contains("airl"), "{e}");
        let e = err("[axes]\n\"run.target_fraction\" = [1.5]\n");
        assert!(e.contains("target_fraction"), "{e}");
        let e = err("[axes]\n\"encoder.no_such_key\" = [1]\n");
        assert!(e.contains("no_such_key"), "{e}");
        let e = err("[base]\nenvv = \"ant\"\n");
        assert!(e.contains("envv"), "{e}");
        let e = err("[base]\nenv = \"hopper\"\n");
        assert!(e.contains("hopper"), "{e}");
        let e = err("[axes]\nlabel_noise = [\"0.1\"]\n");
        assert!(e.contains("label_noise"), "{e}");
        let e = err("[axes]\nseed = [0, 0]\n");
        assert!(e.contains("both named `seed-0`"), "{e}");
        let e = err("[axes]\nvariant = [\"wo-f\"]\n[variants.wo-g]\nmethod = \"contrairl\"\n");
        assert!(
            e.contains("variant `wo-f` is not defined") && e.contains("wo-g"),
            "{e}"
        );
        let e = err("[variants.a]\nmethod = \"sfm\"\n");
        assert!(e.contains("no `variant` axis"), "{e}");
        let e =
            err("[axes]\nvariant = [\"a\"]\nmethod = [\"sfm\"]\n[variants.a]\nmethod = \"sfm\"\n");
        assert!(
            e.contains("sets the method and there is a `method` axis"),
            "{e}"
        );
        let e =
            err("[set]\nrun.epochs = 2\n[axes]\nvariant = [\"a\"]\n[variants.a]\nrun.epochs = 3\n");
        assert!(e.contains("both by variant `a` and under [set]"), "{e}");
        let e = err("[axes]\nvariant = [\"a\"]\n[variants.a]\nmethod = \"airl\"\n");
        assert!(e.contains("variant `a`") && e.contains("airl"), "{e}");
        let e = err("[axes]\nvariant = [\"a\"]\n[variants.a]\n\"encoder.no_such_key\" = 1\n");
        assert!(e.contains("no_such_key"), "{e}");
    }

    #[test]
    fn variants_bundle_a_method_and_config_keys() {
        let g = Grid::parse(
            r#"
[axes]
variant = ["wo-f", "sfm"]
seed = [0, 1]
[variants.wo-f]
method = "contrairl"
encoder.factorized = false
"encoder.joint_weight" = 0.0
[variants.sfm]
method = "sfm"
"#,
            "g",
        )
        .unwrap();
        let runs = g.expand().unwrap();
        let names: Vec<&str> = runs.iter().map(|r| r.name.as_str()).collect();
        assert_eq!(
            names,
            ["wo-f_seed-0", "wo-f_seed-1", "sfm_seed-0", "sfm_seed-1"]
        );
        assert_eq!(runs[1].method, Method::Contrairl);
        assert!(!runs[1].config.encoder.factorized);
        assert_eq!(runs[1].config.encoder.joint_weight, 0.0);
        assert_eq!(runs[1].config.run.seed, 1);
        assert_eq!(runs[2].method, Method::Sfm);
        assert!(
            runs[2].config.encoder.factorized,
            "a variant's keys stay its own"
        );
        assert_eq!(
            runs[0].coords[0],
            ("variant".to_string(), "wo-f".to_string())
        );
    }
}
