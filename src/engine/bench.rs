//! The `bench` subcommand's work: the paper's hot kernels timed on each backend side by side
//! (pairwise loss at N = 4800, the encoders at 4800, SAC-sized MLPs at batch 1024 for M = 1
//! and 12), with GFLOP/s or pairs/s, the speed-up over the CPU backend, the CPU share of each
//! case, and the CPU's measured peak ([`super::peak`]) with each GFLOP/s case's fraction of it.

use std::time::{Duration, Instant};

use super::clock::{Stamp, BUSY_SHARE};
use super::cpu::gemm::{gemm, GemmLib};
use super::devices::DeviceRequest;
use super::error::Result;
use super::nn::{Encoder, EncoderSpec, InContext, Mlp, MlpSpec};
use super::peak::{self, Peak};
use super::shapes::{Act, PairwiseSpec};
use super::testing::{ints, uniform, unit_rows};
use super::{Backend, CpuBackend, GpuBackend};

/// What to run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchConfig {
    /// The backend timed next to the CPU backend (`cpu` times the CPU alone; `auto` adds a
    /// hardware GPU when there is one).
    pub device: DeviceRequest,
    /// Smaller sizes (pairwise N = 1000, encoders N = 1000, MLP batch 256) so the software
    /// adapter finishes quickly. Applies to every backend of the run, so speed-ups stay fair.
    pub quick: bool,
    /// Minimum measured time per case.
    pub min_time: Duration,
    /// Run only the cases of these groups (`pairwise`, `encoder`, `mlp`); empty = all.
    pub only: Vec<String>,
}

impl BenchConfig {
    /// Whether the cases of `group` run (`only` empty: all).
    fn wants(&self, group: &str) -> bool {
        self.only.is_empty() || self.only.iter().any(|o| o == group)
    }
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            device: DeviceRequest::Auto,
            quick: false,
            min_time: Duration::from_millis(500),
            only: Vec::new(),
        }
    }
}

/// One timed case on one backend.
#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchCase {
    pub case: String,
    pub size: String,
    pub backend: String,
    pub calls: usize,
    /// Median time per call.
    pub ms_per_call: f64,
    /// Fastest call.
    pub ms_best: f64,
    /// Work per second in `unit`.
    pub rate: f64,
    pub unit: &'static str,
    /// CPU time / this backend's time for the same case (1 for the CPU itself).
    pub speedup_vs_cpu: Option<f64>,
    /// The process's CPU time over wall time × threads while the case ran (near 1 for a CPU
    /// case with every thread busy; below 0.8 the machine was busy).
    pub cpu_share: Option<f64>,
    /// A CPU case's GFLOP/s over the sustained GEMM peak ([`Peak::sustained`]).
    pub of_peak: Option<f64>,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchReport {
    pub config: BenchConfig,
    pub cpu_threads: usize,
    /// The CPU's measured peak (the default GEMM library's).
    pub peak: Peak,
    pub backends: Vec<String>,
    pub cases: Vec<BenchCase>,
}

impl BenchReport {
    /// A plain-text table, one line per case and backend.
    pub fn to_table(&self) -> String {
        let mut s = format!(
            "backends: {}\ncpu threads: {}\n{}{}\nms/call is the median call, rate uses it\n",
            self.backends.join(" | "),
            self.cpu_threads,
            self.peak.to_lines(),
            if self.config.quick {
                "\nQUICK sizes (--quick): not the paper's sizes"
            } else {
                ""
            }
        );
        s += &format!(
            "{:<34} {:<34} {:<28} {:>10} {:>9} {:>10} {:>10} {:>8} {:>6} {:>6}\n",
            "case",
            "size",
            "backend",
            "ms/call",
            "best ms",
            "rate",
            "unit",
            "vs cpu",
            "cpu%",
            "%peak"
        );
        for c in &self.cases {
            s += &format!(
                "{:<34} {:<34} {:<28} {:>10.3} {:>9.3} {:>10.2} {:>10} {:>8} {:>6} {:>6}\n",
                c.case,
                c.size,
                truncate(&c.backend, 28),
                c.ms_per_call,
                c.ms_best,
                c.rate,
                c.unit,
                c.speedup_vs_cpu.map_or("-".into(), |v| format!("{v:.2}x")),
                c.cpu_share
                    .map_or("-".into(), |v| format!("{:.0}", 100.0 * v)),
                c.of_peak
                    .map_or("-".into(), |v| format!("{:.0}", 100.0 * v)),
            );
        }
        s += "cpu%: the process's CPU time over wall time × cpu threads while the case ran";
        let busy = self
            .cases
            .iter()
            .filter(|c| c.backend.starts_with("cpu") && c.cpu_share.is_some_and(|v| v < BUSY_SHARE))
            .count();
        if busy > 0 {
            s += &format!(
                "\n{busy} CPU case(s) got less than 80% of the threads: the machine was busy (or the case leaves threads idle); compare their times with care"
            );
        }
        s + "\n"
    }
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        s.chars().take(n - 1).collect::<String>() + "…"
    }
}

/// Calls, median and fastest seconds per call, and the CPU share of the measured span.
pub struct Measured {
    pub calls: usize,
    pub secs: f64,
    pub best: f64,
    pub cpu_share: Option<f64>,
}

impl Measured {
    /// The report row of this measurement: `case` of `size` on `backend`, `work` units (e.g.
    /// GFLOP) per call; against `peak` when the unit is GFLOP/s and the backend the CPU.
    pub fn row(
        self,
        case: String,
        size: String,
        backend: &str,
        work: f64,
        unit: &'static str,
        peak: Option<&Peak>,
    ) -> BenchCase {
        let timed = Timed {
            case,
            size,
            measured: self,
            work,
            unit,
        };
        rows(vec![timed], backend, None, peak).remove(0)
    }
}

/// Times `f` (which must finish its device work, e.g. by reading back a loss) call by call
/// until `min_time` has passed (at least 5 calls, after one warm-up call). The median resists
/// other load on the machine; the CPU share (process CPU time / (wall × the pool's threads))
/// says how much of it there was.
pub fn time(min_time: Duration, mut f: impl FnMut() -> Result<()>) -> Result<Measured> {
    f()?;
    let stamp = Stamp::now();
    let start = Instant::now();
    let mut samples = Vec::new();
    while samples.len() < 5 || start.elapsed() < min_time {
        let t = Instant::now();
        f()?;
        samples.push(t.elapsed().as_secs_f64());
        if samples.len() >= 10_000 {
            break;
        }
    }
    let cpu_share = stamp.elapsed().share(rayon::current_num_threads());
    samples.sort_by(f64::total_cmp);
    Ok(Measured {
        calls: samples.len(),
        secs: samples[samples.len() / 2],
        best: samples[0],
        cpu_share,
    })
}

struct Timed {
    case: String,
    size: String,
    measured: Measured,
    work: f64,
    unit: &'static str,
}

/// Pairwise loss fwd+bwd, both spaces' pipelines: normalise, fused loss, normalise backward.
fn pairwise_case<B: Backend>(b: &B, n: usize, dims: &[usize], min_time: Duration) -> Result<Timed> {
    struct Space<B: Backend> {
        spec: PairwiseSpec,
        z: B::Buf,
        u: B::Buf,
        norms: B::Buf,
        du: B::Buf,
        dz: B::Buf,
    }
    let factor = b.upload_u32(&ints(1, n, 4))?;
    let phase = b.upload(&uniform(2, n, 0.0, 1.0))?;
    let mut spaces: Vec<Space<B>> = dims
        .iter()
        .map(|&d| {
            Ok(Space {
                spec: PairwiseSpec::paper(n, d),
                z: b.upload(&unit_rows(d as u64, n, d))?,
                u: b.zeros(n * d)?,
                norms: b.zeros(n)?,
                du: b.zeros(n * d)?,
                dz: b.zeros(n * d)?,
            })
        })
        .collect::<Result<_>>()?;
    let mut loss = b.zeros(dims.len())?;
    let measured = time(min_time, || {
        for (i, s) in spaces.iter_mut().enumerate() {
            let d = s.spec.dim;
            b.l2_normalize(n, d, &s.z, &mut s.u, &mut s.norms)?;
            b.pairwise_margin(&s.spec, &s.u, &factor, &phase, &mut s.du, &mut loss, i)?;
            b.l2_normalize_backward(n, d, &s.u, &s.norms, &s.du, &mut s.dz)?;
        }
        b.read(&loss).map(|_| ())
    })?;
    let ds: Vec<String> = dims.iter().map(|d| d.to_string()).collect();
    Ok(Timed {
        case: format!("pairwise loss fwd+bwd d={}", ds.join("+")),
        size: format!("N={n}, {} pairs/space", n * (n - 1) / 2),
        measured,
        work: (dims.len() * n * (n - 1) / 2) as f64 / 1e6,
        unit: "Mpairs/s",
    })
}

/// Encoder (context-modulated layer + trunk) fwd+bwd.
fn encoder_case<B: Backend>(
    b: &B,
    spec: EncoderSpec,
    name: &str,
    n: usize,
    min_time: Duration,
) -> Result<Timed> {
    let g = spec.groups;
    let desc: Vec<f32> = (0..g * g)
        .map(|i| (i % (g + 1) == 0) as u8 as f32)
        .collect();
    let d = b.upload(&desc)?;
    let s = b.upload(&uniform(3, n * spec.state_dim, -1.0, 1.0))?;
    let ids = b.upload_u32(&ints(4, n, g as u32))?;
    let dz = b.upload(&uniform(5, n * spec.latent, -1.0, 1.0))?;
    let size = format!(
        "N={n}, s={}, hidden {:?}→{}",
        spec.state_dim, spec.hidden, spec.latent
    );
    let flops = encoder_flops(&spec, n);
    let mut enc = Encoder::new(b, spec, n, 1)?;
    let measured = time(min_time, || {
        enc.forward(b, InContext::new(&d, &s, &ids))?;
        enc.backward(b, InContext::new(&d, &s, &ids), &dz)?;
        b.read(&enc.input.ctx.grads).map(|_| ())
    })?;
    Ok(Timed {
        case: format!("encoder fwd+bwd ({name})"),
        size,
        measured,
        work: flops / 1e9,
        unit: "GFLOP/s",
    })
}

/// Flops of an encoder fwd+bwd on `n` rows: the gathered input layer's forward and weight
/// gradient (`2 F_in`; it takes no input gradient), the trunk's forward, weight and input
/// gradients (`3 F_T`); the descriptor MLP (a few rows) is not counted.
fn encoder_flops(spec: &EncoderSpec, n: usize) -> f64 {
    let f_in = 2.0 * (n * spec.state_dim * spec.hidden[0]) as f64;
    let mut sizes = spec.hidden.clone();
    sizes.push(spec.latent);
    let f_trunk: f64 = sizes
        .windows(2)
        .map(|w| 2.0 * (n * w[0] * w[1]) as f64)
        .sum();
    2.0 * f_in + 3.0 * f_trunk
}

/// Flops of an MLP fwd+bwd without dx of the first layer.
fn mlp_flops(spec: &MlpSpec, batch: usize) -> f64 {
    let layers = spec.layers(batch);
    layers
        .iter()
        .enumerate()
        .map(|(l, (d, _, _))| d.forward_flops() * if l == 0 { 2.0 } else { 3.0 })
        .sum()
}

fn mlp_case<B: Backend>(
    b: &B,
    name: &str,
    spec: MlpSpec,
    batch: usize,
    min_time: Duration,
) -> Result<Timed> {
    let m = spec.models;
    let (inp, out) = (spec.sizes[0], *spec.sizes.last().expect("sizes"));
    let x = b.upload(&uniform(6, m * batch * inp, -1.0, 1.0))?;
    let dout = b.upload(&uniform(7, m * batch * out, -1.0, 1.0))?;
    let flops = mlp_flops(&spec, batch);
    let size = format!("M={m}, B={batch}, {:?}", spec.sizes);
    let mut net = Mlp::new(b, spec, batch, 1)?;
    let mut probe = b.zeros(1)?;
    let measured = time(min_time, || {
        net.forward(b, &x)?;
        net.backward(b, &x, &dout, None)?;
        b.copy(&net.grads, 0, &mut probe, 0, 1)?;
        b.read(&probe).map(|_| ())
    })?;
    Ok(Timed {
        case: format!("MLP fwd+bwd ({name})"),
        size,
        measured,
        work: flops / 1e9,
        unit: "GFLOP/s",
    })
}

/// `(x, W, y, dW, dx)` of one layer, row-major, for the GEMM reference.
type LayerMats = (Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>);

/// One GEMM library alone on the GEMMs of the same MLP fwd+bwd (`y = x Wᵀ`, `dW = yᵀ x`,
/// `dx = y W` per layer, the first layer without `dx`): the figure the MLP is held to.
fn gemm_reference(lib: GemmLib, spec: &MlpSpec, batch: usize, min_time: Duration) -> Result<Timed> {
    let parallel = spec.models == 1;
    let layers = spec.layers(batch);
    let mats: Vec<LayerMats> = layers
        .iter()
        .map(|(d, _, _)| {
            let (i, o) = (d.inp, d.out);
            (
                (0..batch * i).map(|v| (v % 7) as f32 * 0.1).collect(), // x (B, in)
                (0..o * i).map(|v| (v % 5) as f32 * 0.1).collect(),     // W (out, in)
                vec![0.0; batch * o],                                   // y (B, out)
                vec![0.0; o * i],                                       // dW (out, in)
                vec![0.0; batch * i],                                   // dx (B, in)
            )
        })
        .collect();
    let dims: Vec<(usize, usize)> = layers.iter().map(|(d, _, _)| (d.inp, d.out)).collect();
    let mut per_model: Vec<_> = (0..spec.models).map(|_| mats.clone()).collect();
    let one = |ms: &mut Vec<LayerMats>| {
        for (l, ((x, w, y, dw, dx), &(i, o))) in ms.iter_mut().zip(&dims).enumerate() {
            gemm(lib, y, (batch, o, i), false, x, false, w, true, parallel);
            gemm(lib, dw, (o, i, batch), false, y, true, x, false, parallel);
            if l > 0 {
                gemm(lib, dx, (batch, i, o), false, y, false, w, false, parallel);
            }
        }
    };
    let measured = time(min_time, || {
        use rayon::prelude::*;
        if spec.models == 1 {
            one(&mut per_model[0]);
        } else {
            per_model.par_iter_mut().for_each(one);
        }
        Ok(())
    })?;
    Ok(Timed {
        case: format!("{} GEMMs alone (same shapes)", lib.name()),
        size: format!("M={}, B={batch}, {:?}", spec.models, spec.sizes),
        measured,
        work: mlp_flops(spec, batch) / 1e9,
        unit: "GFLOP/s",
    })
}

/// SAC-sized networks at the paper preset's `batch` (HalfCheetah: critic obs 17 + act 6 →
/// 256 → 256 → 1, actor 17 → 256 → 256 → 12) and the quick preset's ([64, 64], batch 256, the
/// 12 agents of a HalfCheetah run): `(name, spec, batch)`.
fn sac_specs(batch: usize) -> Vec<(&'static str, MlpSpec, usize)> {
    let mk = |m, sizes: Vec<usize>| MlpSpec {
        models: m,
        sizes,
        hidden: Act::Relu,
        output: Act::Identity,
    };
    vec![
        ("SAC critic", mk(1, vec![23, 256, 256, 1]), batch),
        ("SAC critic", mk(12, vec![23, 256, 256, 1]), batch),
        ("SAC actor", mk(1, vec![17, 256, 256, 12]), batch),
        ("SAC actor", mk(12, vec![17, 256, 256, 12]), batch),
        ("SAC critic, quick", mk(12, vec![23, 64, 64, 1]), 256),
        ("SAC actor, quick", mk(12, vec![17, 64, 64, 12]), 256),
    ]
}

/// The cases of `cfg` on `b`; `with_gemm_reference` adds, after each MLP, every linked GEMM
/// library alone on its shapes.
fn all_cases<B: Backend>(
    b: &B,
    cfg: &BenchConfig,
    with_gemm_reference: bool,
) -> Result<Vec<Timed>> {
    let n = if cfg.quick { 1000 } else { 4800 };
    let batch = if cfg.quick { 256 } else { 1024 };
    let t = cfg.min_time;
    let mut out = Vec::new();
    if cfg.wants("pairwise") {
        out.push(pairwise_case(b, n, &[4], t)?);
        out.push(pairwise_case(b, n, &[2], t)?);
        out.push(pairwise_case(b, n, &[4, 2], t)?);
    }
    if cfg.wants("encoder") {
        out.push(encoder_case(
            b,
            EncoderSpec::paper_dynamics(17, 4),
            "dynamics",
            n,
            t,
        )?);
        out.push(encoder_case(
            b,
            EncoderSpec::paper_goal(17, 4),
            "goal",
            n,
            t,
        )?);
    }
    if cfg.wants("mlp") {
        for (name, spec, batch) in sac_specs(batch) {
            out.push(mlp_case(b, name, spec.clone(), batch, t)?);
            if with_gemm_reference {
                for &lib in GemmLib::available() {
                    out.push(gemm_reference(lib, &spec, batch, t)?);
                }
            }
        }
    }
    Ok(out)
}

/// The table rows of `timed` on `backend`, each against the CPU backend's row of the same case
/// (`cpu`; `None` for the CPU backend itself) and, for a CPU case in GFLOP/s, against `peak`.
fn rows(
    timed: Vec<Timed>,
    backend: &str,
    cpu: Option<&[BenchCase]>,
    peak: Option<&Peak>,
) -> Vec<BenchCase> {
    timed
        .into_iter()
        .map(|t| {
            let m = &t.measured;
            let rate = t.work / m.secs;
            let of_peak = peak
                .filter(|_| t.unit == "GFLOP/s")
                .map(|p| rate / p.sustained());
            let ms = m.secs * 1e3;
            let speedup = match cpu {
                None => Some(1.0),
                Some(cpu) => cpu
                    .iter()
                    .find(|c| c.case == t.case && c.size == t.size)
                    .map(|c| c.ms_per_call / ms),
            };
            BenchCase {
                case: t.case,
                size: t.size,
                backend: backend.to_string(),
                calls: m.calls,
                ms_per_call: ms,
                ms_best: m.best * 1e3,
                rate,
                unit: t.unit,
                speedup_vs_cpu: speedup,
                cpu_share: m.cpu_share,
                of_peak,
            }
        })
        .collect()
}

/// Runs every case on the CPU backend (each linked GEMM library for the MLPs) and, when
/// given, on `gpu` (the device `cfg.device` selected; the caller opens it once).
pub fn run_bench(cfg: &BenchConfig, gpu: Option<&GpuBackend>) -> Result<BenchReport> {
    let cpu = CpuBackend::new();
    let peak = peak::probe(cpu.gemm(), cfg.quick);
    let mut backends = vec![cpu.name()];
    let mut cases = rows(all_cases(&cpu, cfg, true)?, &cpu.name(), None, Some(&peak));
    // the MLPs again on the CPU backend with each other GEMM library this build links
    let others = GemmLib::available().iter().filter(|&&l| l != cpu.gemm());
    for &lib in others.filter(|_| cfg.wants("mlp")) {
        let alt = CpuBackend::with_gemm(lib);
        let only_mlp = BenchConfig {
            only: vec!["mlp".into()],
            ..cfg.clone()
        };
        backends.push(alt.name());
        let cpu_rows = cases.clone();
        cases.extend(rows(
            all_cases(&alt, &only_mlp, false)?,
            &alt.name(),
            Some(&cpu_rows),
            Some(&peak),
        ));
    }
    if let Some(g) = gpu {
        backends.push(g.name());
        let cpu_rows = cases.clone();
        cases.extend(rows(
            all_cases(g, cfg, false)?,
            &g.name(),
            Some(&cpu_rows),
            None,
        ));
    }
    Ok(BenchReport {
        config: cfg.clone(),
        cpu_threads: rayon::current_num_threads(),
        peak,
        backends,
        cases,
    })
}
