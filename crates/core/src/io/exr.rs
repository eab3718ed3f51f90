//! OpenEXR float slices (the `exr` crate): the x–z plane of one frame at mid-y, z up, with
//! the level set in channel `phi` and, given a deformation, its components `u.x`, `u.y`,
//! `u.z`, `u.t` and magnitude `u.mag` (cells and frames) — for inspection in Nuke, Blender's
//! image editor or any EXR viewer, at full float precision.

use std::path::Path;

use exr::prelude::*;

use crate::error::{Error, Result};
use crate::field::{Field4, VecField4};

/// Writes the mid-y slice of frame `t` of `field` (and of `flow`, when given) to `path`.
pub fn write_slice(path: &Path, field: &Field4, t: usize, flow: Option<&VecField4>) -> Result<()> {
    let d = field.dims();
    if t >= d.nt {
        return Err(Error::invalid(format!(
            "frame {t} is past the last frame {}",
            d.nt - 1
        )));
    }
    if let Some(u) = flow {
        if u.dims() != d {
            return Err(Error::invalid(format!(
                "the flow is {} but the animation is {d}",
                u.dims()
            )));
        }
    }
    let y = d.ny / 2;
    // Image row 0 is the top: z = nz − 1.
    let slice = |values: &[f32]| -> Vec<f32> {
        (0..d.nz)
            .rev()
            .flat_map(|z| (0..d.nx).map(move |x| d.idx(x, y, z, t)))
            .map(|i| values[i])
            .collect()
    };
    let mut channels: SmallVec<[AnyChannel<FlatSamples>; 4]> = SmallVec::new();
    channels.push(AnyChannel::new(
        "phi",
        FlatSamples::F32(slice(field.data())),
    ));
    if let Some(u) = flow {
        let comps: Vec<Vec<f32>> = (0..4).map(|c| slice(u.comp(c))).collect();
        let mag = (0..comps[0].len())
            .map(|i| (0..4).map(|c| comps[c][i].powi(2)).sum::<f32>().sqrt())
            .collect();
        for (c, name) in ["u.x", "u.y", "u.z", "u.t"].iter().enumerate() {
            channels.push(AnyChannel::new(*name, FlatSamples::F32(comps[c].clone())));
        }
        channels.push(AnyChannel::new("u.mag", FlatSamples::F32(mag)));
    }
    let layer = Layer::new(
        (d.nx, d.nz),
        LayerAttributes::named(format!("frame {t}, y = {y}").as_str()),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(channels),
    );
    let tmp = super::atomic::temp_path(path);
    let written = Image::from_layer(layer)
        .write()
        .to_file(&tmp)
        .map_err(|e| Error::file(path, format!("cannot write OpenEXR: {e}")));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Dims;
    use glam::Vec4;

    #[test]
    fn a_slice_reads_back_with_its_channels() {
        let d = Dims::new(6, 4, 5, 3);
        let f = Field4::from_fn(d, |[x, _, z, t]| {
            x as f32 + 10.0 * z as f32 + 100.0 * t as f32
        });
        let u = VecField4::from_fn(d, |[x, ..]| Vec4::new(x as f32, 0.0, 0.0, 0.0));
        let dir = std::env::temp_dir().join(format!("l0flow-exr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("s.exr");
        write_slice(&p, &f, 2, Some(&u)).unwrap();
        let img = read_all_flat_layers_from_file(&p).unwrap();
        let layer = &img.layer_data[0];
        assert_eq!(layer.size, Vec2(6, 5));
        let names: Vec<String> = layer
            .channel_data
            .list
            .iter()
            .map(|c| c.name.to_string())
            .collect();
        assert_eq!(names.len(), 6, "{names:?}");
        let phi = layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.eq("phi"))
            .unwrap();
        // Row 0 is the top (z = 4): the first sample is x = 0, z = 4, t = 2.
        assert_eq!(
            phi.sample_data.value_by_flat_index(0).to_f32(),
            40.0 + 200.0
        );
        assert_eq!(
            phi.sample_data.value_by_flat_index(3).to_f32(),
            3.0 + 40.0 + 200.0
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
