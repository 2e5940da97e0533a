//! Trained parameters and their optimisers in a checkpoint, the way every learner writes
//! them (SAC's agents and each method's networks): flat f32 tensors checked on reading, and
//! Adam's moments and step count beside their parameters.

use crate::data::checkpoint::{Checkpoint, Tensor};
use crate::engine::nn::Adam;
use crate::engine::Backend;

/// Stores a flat f32 array under `name`.
pub fn put(ck: &mut Checkpoint, name: String, data: &[f32]) {
    ck.insert(&name, Tensor::f32(&[data.len()], data));
}

/// The flat f32 array `name`, checked to hold `len` values (`usize::MAX`: any length).
pub fn take(ck: &Checkpoint, name: &str, len: usize) -> anyhow::Result<Vec<f32>> {
    let t = ck
        .tensors
        .get(name)
        .ok_or_else(|| anyhow::anyhow!("{}: missing tensor `{name}`", ck.source.display()))?;
    let n: usize = t.shape.iter().product();
    anyhow::ensure!(
        len == usize::MAX || n == len,
        "{}: tensor `{name}` has {n} values, expected {len} (was the checkpoint written with another config?)",
        ck.source.display()
    );
    Ok(t.to_f32().into_owned())
}

/// An optimiser's moments as `<name>.m`, `<name>.v` and its step count as metadata `<name>.t`.
pub fn save_adam<B: Backend>(
    b: &B,
    ck: &mut Checkpoint,
    name: &str,
    opt: &Adam<B>,
) -> anyhow::Result<()> {
    let (m, v, t) = opt.export(b)?;
    put(ck, format!("{name}.m"), &m);
    put(ck, format!("{name}.v"), &v);
    ck.meta(&format!("{name}.t"), t);
    Ok(())
}

/// Restores what [`save_adam`] wrote, for `len` parameters.
pub fn load_adam<B: Backend>(
    b: &B,
    ck: &Checkpoint,
    name: &str,
    len: usize,
    opt: &mut Adam<B>,
) -> anyhow::Result<()> {
    let m = take(ck, &format!("{name}.m"), len)?;
    let v = take(ck, &format!("{name}.v"), len)?;
    let t: u32 = ck.get_meta(&format!("{name}.t"))?.parse()?;
    opt.import(b, &m, &v, t)?;
    Ok(())
}

/// Trained buffers and their optimisers: each `(part, parameters, optimiser)` as the tensor
/// `<name>.<part>` and the moments [`save_adam`] writes under `<name>.<part>.adam`.
pub fn save_trained<B: Backend>(
    b: &B,
    ck: &mut Checkpoint,
    name: &str,
    parts: &[(&str, &B::Buf, &Adam<B>)],
) -> anyhow::Result<()> {
    for (part, params, opt) in parts {
        put(ck, format!("{name}.{part}"), &b.read(params)?);
        save_adam(b, ck, &format!("{name}.{part}.adam"), opt)?;
    }
    Ok(())
}

/// Restores what [`save_trained`] wrote into the same parts: every tensor is read (and
/// checked against its buffer's length) before any is written, then every optimiser.
pub fn load_trained<B: Backend>(
    b: &B,
    ck: &Checkpoint,
    name: &str,
    parts: &mut [(&str, &mut B::Buf, &mut Adam<B>)],
) -> anyhow::Result<()> {
    let mut values = Vec::with_capacity(parts.len());
    for (part, params, _) in parts.iter() {
        values.push(take(ck, &format!("{name}.{part}"), b.len(params))?);
    }
    for ((_, params, _), v) in parts.iter_mut().zip(&values) {
        b.write(params, v)?;
    }
    for ((part, _, opt), v) in parts.iter_mut().zip(&values) {
        load_adam(b, ck, &format!("{name}.{part}.adam"), v.len(), opt)?;
    }
    Ok(())
}
