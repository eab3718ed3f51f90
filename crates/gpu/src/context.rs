//! Adapter and device: pick an adapter, request *its* limits (not wgpu's defaults), and
//! turn wgpu's uncaptured errors into recorded ones instead of panics.

use std::sync::{Arc, Mutex};

use l0flow_core::Error;

/// Which adapters to accept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AdapterPreference {
    /// A hardware GPU if there is one, else a software adapter (lavapipe).
    Any,
    /// Only a hardware GPU (discrete, integrated or virtual); used by `--backend auto`.
    HardwareOnly,
}

/// The device, its queue, and what we know about it.
pub struct GpuContext {
    /// The logical device all buffers and pipelines live on.
    pub device: wgpu::Device,
    /// The device's queue: kernel submissions and buffer writes.
    pub queue: wgpu::Queue,
    /// The chosen adapter: name, device type, backend, driver.
    pub info: wgpu::AdapterInfo,
    /// The adapter's own limits, as requested for the device.
    pub limits: wgpu::Limits,
    /// The first uncaptured device error, if any (validation, out of memory, …).
    pub errors: Arc<Mutex<Option<String>>>,
}

fn rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

/// True for a software adapter (lavapipe, SwiftShader, WARP).
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

/// How to get an adapter where there is none.
pub const NO_ADAPTER_HELP: &str = "no GPU adapter found (wgpu saw no Vulkan/Metal/DX12 device). \
On Linux without a GPU install Mesa's software Vulkan driver: `apt-get install mesa-vulkan-drivers`; \
or use `--backend cpu`";

impl GpuContext {
    /// Opens the best adapter allowed by `pref`.
    pub fn new(pref: AdapterPreference) -> Result<Self, Error> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor {
            backends: wgpu::Backends::PRIMARY,
            ..wgpu::InstanceDescriptor::new_without_display_handle_from_env()
        });
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::PRIMARY));
        adapters.retain(|a| {
            let i = a.get_info();
            pref == AdapterPreference::Any || !is_software(&i)
        });
        adapters.sort_by_key(|a| rank(a.get_info().device_type));
        let adapter = adapters.into_iter().next().ok_or_else(|| {
            Error::Backend(match pref {
                AdapterPreference::Any => NO_ADAPTER_HELP.to_string(),
                AdapterPreference::HardwareOnly => "no hardware GPU adapter found".to_string(),
            })
        })?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        // The largest kernel's storage buffers, as the shaders declare them.
        let needed = crate::registry::storage_buffers_needed();
        if limits.max_storage_buffers_per_shader_stage < needed {
            return Err(Error::Backend(format!(
                "GPU adapter {} allows {} storage buffers per shader stage; l0flow needs {needed}",
                info.name, limits.max_storage_buffers_per_shader_stage
            )));
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("l0flow"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            Error::Backend(format!(
                "GPU adapter {}: cannot open a device: {e}",
                info.name
            ))
        })?;
        let errors = Arc::new(Mutex::new(None));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let mut s = sink.lock().unwrap();
            if s.is_none() {
                *s = Some(e.to_string());
            }
        }));
        Ok(GpuContext {
            device,
            queue,
            info,
            limits,
            errors,
        })
    }

    /// A one-line description: name, type, driver.
    pub fn describe(&self) -> String {
        format!(
            "gpu ({}, {:?}, {:?}{})",
            self.info.name,
            self.info.device_type,
            self.info.backend,
            if self.info.driver_info.is_empty() {
                String::new()
            } else {
                format!(", {}", self.info.driver_info)
            }
        )
    }

    /// Fails with the first uncaptured device error, if one happened.
    pub fn check(&self) -> Result<(), Error> {
        match self.errors.lock().unwrap().take() {
            Some(e) => Err(Error::Backend(format!("GPU error: {e}"))),
            None => Ok(()),
        }
    }
}
