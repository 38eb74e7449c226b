//! Loading libvulkan at run time and creating the instance.
//!
//! The loader is opened with `dlopen` (ash's `loaded` feature), never linked,
//! so a machine without Vulkan gets [`Error::MissingDriver`] naming the
//! package to install instead of a binary that does not start.

use std::ffi::{CStr, OsString};
use std::path::PathBuf;

use ash::vk;
use yamata_compute::{BackendKind, Error, FloatAtomicsPolicy, Result};

use crate::error::driver;
use crate::validation;

/// What `libvulkan` is called in messages, and the packages that provide a
/// loader and a driver on Debian.
const LIBRARY: &str = "libvulkan.so.1";
const PACKAGES: &str = "libvulkan1 mesa-vulkan-drivers";

/// Env var: load this file instead of the system's `libvulkan.so.1`.
pub const LIBRARY_ENV: &str = "YAMATA_VULKAN_LIBRARY";
/// Env var: `1` turns the Khronos validation layer on (when installed).
pub const VALIDATION_ENV: &str = "YAMATA_VULKAN_VALIDATION";

/// The oldest Vulkan this backend runs on: SPIR-V 1.3, subgroup properties
/// and `vkGetPhysicalDeviceProperties2` are all core in 1.1.
pub(crate) const MIN_API: u32 = vk::API_VERSION_1_1;

/// How to open Vulkan. [`InstanceOptions::from_env`] is what [`crate::devices`] uses.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct InstanceOptions {
    /// Enable `VK_LAYER_KHRONOS_validation`, with synchronization
    /// validation, if it is installed (a warning is logged and the instance
    /// runs without it otherwise). Its messages go to `tracing`; errors are
    /// counted by [`crate::validation_error_count`].
    pub validation: bool,
    /// Load this loader library instead of the system's `libvulkan.so.1`.
    pub library: Option<PathBuf>,
    /// Native float atomics where a device has them, or the lowered
    /// compare-exchange loops everywhere (a device without them always gets
    /// the loops).
    pub float_atomics: FloatAtomicsPolicy,
}

impl InstanceOptions {
    /// `YAMATA_VULKAN_VALIDATION=1`, `YAMATA_VULKAN_LIBRARY=/path` and
    /// `YAMATA_FLOAT_ATOMICS=auto|emulated` ([`FloatAtomicsPolicy::from_env`];
    /// an unknown value is the error).
    pub fn from_env() -> Result<Self> {
        Ok(Self {
            validation: std::env::var(VALIDATION_ENV).is_ok_and(|v| v.trim() == "1"),
            library: std::env::var_os(LIBRARY_ENV)
                .filter(|p| !p.is_empty())
                .map(PathBuf::from),
            float_atomics: FloatAtomicsPolicy::from_env()?,
        })
    }
}

/// A Vulkan instance and the loader it came from. Devices keep it alive
/// through an `Arc`; it is destroyed after the last of them.
pub(crate) struct Instance {
    // `Drop` destroys the messenger and the instance explicitly; the fields
    // (the loaded library last) are released after that.
    pub(crate) instance: ash::Instance,
    /// The instance's API version (the loader's highest).
    pub(crate) api_version: u32,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    /// The loaded library: only held, so it is unloaded after the instance.
    _entry: ash::Entry,
}

impl Instance {
    pub(crate) fn new(options: &InstanceOptions) -> Result<Self> {
        let entry = load_entry(options.library.as_ref().map(|p| p.as_os_str().to_owned()))?;

        // The highest version the loader supports; `None` means a 1.0 loader.
        // SAFETY: a valid entry; the call has no preconditions.
        let loader_version = unsafe { entry.try_enumerate_instance_version() }
            .map_err(|e| driver("vkEnumerateInstanceVersion", e))?
            .unwrap_or(vk::API_VERSION_1_0);
        if loader_version < MIN_API {
            return Err(Error::NoDevice {
                backend: BackendKind::Vulkan,
                reason: format!(
                    "the Vulkan loader supports only {}; Vulkan 1.1 is needed",
                    version_string(loader_version)
                ),
            });
        }
        let api_version = vk::make_api_version(
            0,
            vk::api_version_major(loader_version),
            vk::api_version_minor(loader_version),
            0,
        );

        let layer = if options.validation {
            validation_support(&entry)?
        } else {
            None
        };
        let validation = layer.is_some();
        let sync_validation = layer.is_some_and(|l| l.features);
        let mut layers: Vec<*const std::ffi::c_char> = Vec::new();
        let mut extensions: Vec<*const std::ffi::c_char> = Vec::new();
        if validation {
            layers.push(validation::LAYER_NAME.as_ptr());
            extensions.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        if sync_validation {
            extensions.push(ash::ext::validation_features::NAME.as_ptr());
        }

        let app = vk::ApplicationInfo::default()
            .application_name(c"yamata")
            .engine_name(c"yamata")
            .api_version(api_version);
        // Chained into the create info too, so instance creation and
        // destruction are validated as well.
        let mut messenger_info = validation::messenger_info();
        let mut create = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layers)
            .enabled_extension_names(&extensions);
        // Synchronization validation too: the layer then checks every
        // barrier this backend records (or forgets to).
        let enabled_features = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&enabled_features);
        if validation {
            create = create.push_next(&mut messenger_info);
        }
        if sync_validation {
            create = create.push_next(&mut features);
        }
        // SAFETY: the create info and everything it points to live until the call returns.
        let instance = unsafe { entry.create_instance(&create, None) }.map_err(|e| match e {
            vk::Result::ERROR_INCOMPATIBLE_DRIVER => Error::MissingDriver {
                backend: BackendKind::Vulkan,
                what: "a Vulkan driver (ICD)".into(),
                package: "mesa-vulkan-drivers".into(),
                detail: "the loader found no driver that supports Vulkan 1.1".into(),
            },
            other => driver("vkCreateInstance", other),
        })?;

        let debug = if validation {
            let utils = ash::ext::debug_utils::Instance::new(&entry, &instance);
            // SAFETY: valid instance with VK_EXT_debug_utils enabled.
            match unsafe { utils.create_debug_utils_messenger(&validation::messenger_info(), None) }
            {
                Ok(m) => {
                    validation::mark_active();
                    Some((utils, m))
                }
                Err(e) => {
                    // SAFETY: nothing was created from the instance yet.
                    unsafe { instance.destroy_instance(None) };
                    return Err(driver("vkCreateDebugUtilsMessengerEXT", e));
                }
            }
        } else {
            None
        };
        tracing::debug!(
            api = %version_string(api_version),
            validation,
            sync_validation,
            "created Vulkan instance"
        );
        Ok(Self {
            instance,
            api_version,
            debug,
            _entry: entry,
        })
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        // SAFETY: every device made from this instance holds an `Arc` to it,
        // so none is left; the messenger goes first, then the instance.
        unsafe {
            if let Some((utils, messenger)) = self.debug.take() {
                utils.destroy_debug_utils_messenger(messenger, None);
            }
            self.instance.destroy_instance(None);
        }
    }
}

fn load_entry(library: Option<OsString>) -> Result<ash::Entry> {
    // SAFETY: loading the Vulkan loader runs its initialisers; that is the
    // documented way to use it. The entry outlives everything made from it
    // (`Instance` owns it and destroys the instance first).
    let loaded = unsafe {
        match &library {
            Some(path) => ash::Entry::load_from(path),
            None => ash::Entry::load(),
        }
    };
    loaded.map_err(|e| {
        let tried = library
            .as_ref()
            .map_or_else(|| LIBRARY.to_string(), |p| p.to_string_lossy().into_owned());
        Error::MissingDriver {
            backend: BackendKind::Vulkan,
            what: LIBRARY.into(),
            package: PACKAGES.into(),
            detail: format!("loading `{tried}`: {e}"),
        }
    })
}

/// What the installed validation layer offers.
#[derive(Clone, Copy, Debug)]
struct ValidationSupport {
    /// VK_EXT_validation_features, to turn synchronization validation on.
    features: bool,
}

/// The layer and the debug-utils extension are both needed; without either,
/// log why and run unvalidated (`None`).
fn validation_support(entry: &ash::Entry) -> Result<Option<ValidationSupport>> {
    // SAFETY: plain queries on a valid entry.
    let layers = unsafe { entry.enumerate_instance_layer_properties() }
        .map_err(|e| driver("vkEnumerateInstanceLayerProperties", e))?;
    let has_layer = layers.iter().any(|l| {
        l.layer_name_as_c_str()
            .is_ok_and(|n| n == validation::LAYER_NAME)
    });
    if !has_layer {
        tracing::warn!(
            "{VALIDATION_ENV}=1 but {} is not installed (apt-get install vulkan-validationlayers); running without it",
            validation::LAYER_NAME.to_string_lossy()
        );
        return Ok(None);
    }
    // The layer itself provides both extensions; ask it and the loader.
    let has = |name: &CStr| {
        [None, Some(validation::LAYER_NAME)]
            .into_iter()
            .any(|layer| {
                // SAFETY: plain query on a valid entry.
                unsafe { entry.enumerate_instance_extension_properties(layer) }
                    .is_ok_and(|exts| exts.iter().any(|e| has_name(e, name)))
            })
    };
    if !has(ash::ext::debug_utils::NAME) {
        tracing::warn!(
            "validation requested but VK_EXT_debug_utils is missing; running without it"
        );
        return Ok(None);
    }
    Ok(Some(ValidationSupport {
        features: has(ash::ext::validation_features::NAME),
    }))
}

pub(crate) fn has_name(ext: &vk::ExtensionProperties, name: &CStr) -> bool {
    ext.extension_name_as_c_str().is_ok_and(|n| n == name)
}

/// `1.3.230` for messages.
pub(crate) fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}
