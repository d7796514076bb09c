//! FMI 2.0 co-simulation FMUs of the sampled controller and of the vehicle (SPEC §18): the C of
//! [`crate::ecu_c`] behind an FMI 2.0 C-ABI layer of our own, compiled at export with the
//! machine's C compiler into `binaries/linux64/`, with the model description, the design's
//! matrices in `resources/` and the sources in `sources/` (docs/architecture.md says why
//! generated C and not a Rust library). Deterministic: the GUID is the hash of the design's
//! sources, no date, a fixed zip order and timestamps.

use std::io::Write;
use std::path::Path;
use std::process::Command;

use anyhow::{anyhow, bail, Context, Result};
use sha2::{Digest, Sha256};

use crate::ecu_c::{ascii_unit, CFiles, C_FLAGS};

/// One scalar variable of the model description.
pub struct Var {
    pub name: String,
    pub unit: String,
    pub description: String,
}

/// What an FMU needs besides its C core.
pub struct FmuSpec {
    /// The modelIdentifier and the stem of the C files.
    pub id: &'static str,
    pub description: String,
    pub inputs: Vec<Var>,
    pub outputs: Vec<Var>,
    /// Per output, the inputs (0-based) it depends on directly.
    pub dependencies: Vec<Vec<usize>>,
    /// The step of DefaultExperiment, s.
    pub step: f64,
    /// A controller takes its own tick only; a plant any step.
    pub fixed_step: bool,
    /// `fmu_model.h`: the model's state type and its reset, outputs and step (see [`CONTROLLER_GLUE`]).
    pub glue: String,
    /// Files of resources/ (name, bytes).
    pub resources: Vec<(String, Vec<u8>)>,
}

/// The FMI platform directory of the machine hmas runs on.
fn platform() -> Result<&'static str> {
    if cfg!(all(target_os = "linux", target_arch = "x86_64")) {
        Ok("linux64")
    } else {
        bail!(
            "FMUs are built for linux64 only (this machine is {} {}): take --format c and build \
             the FMI layer with your toolchain",
            std::env::consts::OS,
            std::env::consts::ARCH
        )
    }
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// An FMI unit name (`m/s2`) and its base-unit exponents.
fn fmi_unit(u: &str) -> (String, &'static str) {
    let name = ascii_unit(u).replace('^', "");
    let base = match name.as_str() {
        "m" => r#"m="1""#,
        "m/s2" => r#"m="1" s="-2""#,
        "N" => r#"kg="1" m="1" s="-2""#,
        "rad/s2" => r#"rad="1" s="-2""#,
        _ => "",
    };
    (name, base)
}

/// `{xxxxxxxx-xxxx-xxxx-xxxx-xxxxxxxxxxxx}` from a hash.
fn guid(h: &[u8]) -> String {
    let x = hmas_proto::hex(&h[..16]);
    format!(
        "{{{}-{}-{}-{}-{}}}",
        &x[..8],
        &x[8..12],
        &x[12..16],
        &x[16..20],
        &x[20..32]
    )
}

/// modelDescription.xml.
fn model_description(s: &FmuSpec, guid: &str) -> String {
    let mut units: Vec<(String, &str)> = Vec::new();
    for v in s.inputs.iter().chain(&s.outputs) {
        let u = fmi_unit(&v.unit);
        if !units.iter().any(|x| x.0 == u.0) {
            units.push(u);
        }
    }
    let mut x = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n\
         <fmiModelDescription fmiVersion=\"2.0\" modelName=\"{id}\" guid=\"{guid}\" \
         description=\"{}\" generationTool=\"hmas {}\" variableNamingConvention=\"flat\" \
         numberOfEventIndicators=\"0\">\n\
         \x20 <CoSimulation modelIdentifier=\"{id}\" canHandleVariableCommunicationStepSize=\"{}\" \
         canBeInstantiatedOnlyOncePerProcess=\"false\" canNotUseMemoryManagementFunctions=\"false\" \
         canGetAndSetFMUstate=\"false\" canSerializeFMUstate=\"false\" \
         providesDirectionalDerivative=\"false\"/>\n  <UnitDefinitions>\n",
        xml_escape(&s.description),
        env!("CARGO_PKG_VERSION"),
        !s.fixed_step,
        id = s.id,
    );
    for (name, base) in &units {
        x.push_str(&format!(
            "    <Unit name=\"{}\"><BaseUnit {base}/></Unit>\n",
            xml_escape(name)
        ));
    }
    x.push_str(&format!(
        "  </UnitDefinitions>\n  <DefaultExperiment startTime=\"0\" stepSize=\"{:e}\"/>\n  <ModelVariables>\n",
        s.step
    ));
    let mut vr = 0;
    for v in &s.inputs {
        x.push_str(&format!(
            "    <ScalarVariable name=\"{}\" valueReference=\"{vr}\" description=\"{}\" \
             causality=\"input\" variability=\"continuous\">\n      <Real unit=\"{}\" start=\"0\"/>\n    </ScalarVariable>\n",
            xml_escape(&v.name),
            xml_escape(&v.description),
            xml_escape(&fmi_unit(&v.unit).0)
        ));
        vr += 1;
    }
    // A controller's commands change at its ticks only.
    let variability = if s.fixed_step {
        "discrete"
    } else {
        "continuous"
    };
    for v in &s.outputs {
        x.push_str(&format!(
            "    <ScalarVariable name=\"{}\" valueReference=\"{vr}\" description=\"{}\" \
             causality=\"output\" variability=\"{variability}\" initial=\"calculated\">\n      <Real unit=\"{}\"/>\n    </ScalarVariable>\n",
            xml_escape(&v.name),
            xml_escape(&v.description),
            xml_escape(&fmi_unit(&v.unit).0)
        ));
        vr += 1;
    }
    x.push_str("  </ModelVariables>\n  <ModelStructure>\n");
    let unknowns = |x: &mut String| {
        for (i, deps) in s.dependencies.iter().enumerate() {
            let d: Vec<String> = deps.iter().map(|j| (j + 1).to_string()).collect();
            x.push_str(&format!(
                "      <Unknown index=\"{}\" dependencies=\"{}\"/>\n",
                s.inputs.len() + i + 1,
                d.join(" ")
            ));
        }
    };
    x.push_str("    <Outputs>\n");
    unknowns(&mut x);
    x.push_str("    </Outputs>\n    <InitialUnknowns>\n");
    unknowns(&mut x);
    x.push_str("    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>\n");
    x
}

/// The C compiler: `$CC`, else `cc`.
fn compiler() -> String {
    std::env::var("CC")
        .ok()
        .filter(|s| !s.trim().is_empty())
        .unwrap_or_else(|| "cc".to_string())
}

/// Compiles the sources into the FMU's shared library, in a directory of its own that is
/// removed afterwards.
fn compile(files: &[(String, String)], id: &str) -> Result<Vec<u8>> {
    static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "hmas-fmu-{}-{}",
        std::process::id(),
        COUNT.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let result = (|| {
        for (name, text) in files {
            std::fs::write(dir.join(name), text)?;
        }
        let lib = format!("{id}.so");
        let cc = compiler();
        let sources: Vec<&str> = files
            .iter()
            .map(|f| f.0.as_str())
            .filter(|n| n.ends_with(".c"))
            .collect();
        // Relative names in the compiler's own directory: no path of this machine in the
        // binary, so the same design gives the same bytes.
        let out = Command::new(&cc)
            .current_dir(&dir)
            .args(C_FLAGS)
            .args(["-fPIC", "-shared", "-s", "-o", &lib])
            .args(&sources)
            .output();
        let out = match out {
            Ok(o) => o,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => bail!(
                "no C compiler `{cc}` on this machine: an FMU's binary is compiled from the \
                 generated C at export. Install one (e.g. `apt-get install gcc`) or set CC, or \
                 take `--format c` and build the sources elsewhere; no file written"
            ),
            Err(e) => bail!("cannot run the C compiler `{cc}`: {e}; no file written"),
        };
        if !out.status.success() {
            bail!(
                "the C compiler `{cc}` failed on the FMU's sources (no file written):\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        Ok(std::fs::read(dir.join(&lib))?)
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result
}

/// The FMU of `core` described by `spec`, as zip bytes.
pub fn build(core: &CFiles, spec: &FmuSpec) -> Result<Vec<u8>> {
    let platform = platform()?;
    let sources = vec![
        (format!("{}.h", core.stem), core.header.clone()),
        (format!("{}.c", core.stem), core.source.clone()),
        ("fmu_model.h".to_string(), spec.glue.clone()),
        ("fmi2.c".to_string(), FMI2_C.to_string()),
    ];
    // The design's identity: its sources and its interface.
    let mut h = Sha256::new();
    for (name, text) in &sources {
        h.update(name.as_bytes());
        h.update(text.as_bytes());
    }
    for v in spec.inputs.iter().chain(&spec.outputs) {
        h.update(v.name.as_bytes());
        h.update(v.unit.as_bytes());
    }
    let guid = guid(&h.finalize());
    // The glue header carries the GUID that fmi2Instantiate checks.
    let compiled: Vec<(String, String)> = sources
        .into_iter()
        .map(|(name, text)| match name.as_str() {
            "fmu_model.h" => (name, format!("#define FMU_GUID \"{guid}\"\n{text}")),
            _ => (name, text),
        })
        .collect();
    let lib = compile(&compiled, spec.id)?;
    let md = model_description(spec, &guid);
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default())
        .unix_permissions(0o644);
    let mut put = |name: &str, bytes: &[u8]| -> Result<()> {
        zip.start_file(name, opts)
            .map_err(|e| anyhow!("zip: {e}"))?;
        zip.write_all(bytes)?;
        Ok(())
    };
    put("modelDescription.xml", md.as_bytes())?;
    put(&format!("binaries/{platform}/{}.so", spec.id), &lib)?;
    for (name, bytes) in &spec.resources {
        put(&format!("resources/{name}"), bytes)?;
    }
    for (name, text) in &compiled {
        put(&format!("sources/{name}"), text.as_bytes())?;
    }
    Ok(zip.finish().map_err(|e| anyhow!("zip: {e}"))?.into_inner())
}

/// Writes an FMU's bytes to `out` (an .fmu file).
pub fn write(bytes: &[u8], out: &Path) -> Result<()> {
    std::fs::write(out, bytes).with_context(|| format!("cannot write {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

/// The glue of the controller FMU: its sensors in, its commands out, one tick per step.
pub const CONTROLLER_GLUE: &str = r#"#include "hmas_controller.h"
#define FMU_N_IN HMAS_CONTROLLER_N_Y
#define FMU_N_OUT HMAS_CONTROLLER_N_U
#define FMU_DT HMAS_CONTROLLER_DT
#define FMU_FIXED_STEP 1
typedef hmas_controller_state fmu_model;
static void fmu_reset(fmu_model *m) { hmas_controller_init(m); }
static void fmu_outputs(const fmu_model *m, const double *in, double *out)
{
    int i;
    (void)in;
    for (i = 0; i < FMU_N_OUT; i++) {
        out[i] = m->u[i];
    }
}
static int fmu_step(fmu_model *m, const double *in, double h)
{
    double u[HMAS_CONTROLLER_N_U];
    (void)h;
    hmas_controller_step(m, in, u);
    return 0;
}
"#;

/// The glue of a controller FMU with road preview: the sensors, then the road heights ahead
/// in (`road_ahead_1`, `road_ahead_2`, set with the sensors before each doStep), the commands
/// out; the outputs still depend on no input.
pub const CONTROLLER_PREVIEW_GLUE: &str = r#"#include "hmas_controller.h"
#define FMU_N_IN (HMAS_CONTROLLER_N_Y + HMAS_CONTROLLER_N_R)
#define FMU_N_OUT HMAS_CONTROLLER_N_U
#define FMU_DT HMAS_CONTROLLER_DT
#define FMU_FIXED_STEP 1
typedef hmas_controller_state fmu_model;
static void fmu_reset(fmu_model *m) { hmas_controller_init(m); }
static void fmu_outputs(const fmu_model *m, const double *in, double *out)
{
    int i;
    (void)in;
    for (i = 0; i < FMU_N_OUT; i++) {
        out[i] = m->u[i];
    }
}
static int fmu_step(fmu_model *m, const double *in, double h)
{
    double u[HMAS_CONTROLLER_N_U];
    (void)h;
    hmas_controller_step(m, in, in + HMAS_CONTROLLER_N_Y, u);
    return 0;
}
"#;

/// The glue of the vehicle FMU: commands and road heights in, indices and sensors out.
pub const VEHICLE_GLUE: &str = r#"#include "hmas_vehicle.h"
#define FMU_N_IN HMAS_VEHICLE_N_W
#define FMU_N_OUT HMAS_VEHICLE_N_OUT
#define FMU_DT HMAS_VEHICLE_DT
#define FMU_FIXED_STEP 0
typedef hmas_vehicle_state fmu_model;
static void fmu_reset(fmu_model *m) { hmas_vehicle_init(m); }
static void fmu_outputs(const fmu_model *m, const double *in, double *out)
{
    hmas_vehicle_outputs(m, in, out);
}
static int fmu_step(fmu_model *m, const double *in, double h)
{
    return hmas_vehicle_step(m, in, h);
}
"#;

/// The FMI 2.0 co-simulation C-ABI over a `fmu_model.h` (the same for every FMU hmas writes).
pub const FMI2_C: &str = include_str!("fmi2.c");
