//! Loader for robot_localization's YAML parameter files, so an existing `ekf.yaml` works
//! unchanged.
//!
//! Layouts: ROS 2 (`node: {ros__parameters: {...}}`), ROS 1 (`node: {...}`) or flat parameters.
//! A file may hold several nodes; the one with filter parameters is used, or the one named.
//! Static transforms, which ROS takes from tf, go in an extra top-level section:
//!
//! ```yaml
//! ekf_fusion:
//!   static_transforms:
//!     - parent: base_link
//!       child: imu_link
//!       translation: [0.0, -0.3, 0.52]   # m
//!       rpy: [1.5707963, 0.0, -1.5707963] # roll, pitch, yaw (rad); or quaternion: [x, y, z, w]
//!   sensor_frames:       # frame of each sensor's data (IMU frame, odometry child frame)
//!     imu0: imu_link
//!   reference_frames:    # frame a pose sensor reports in (odometry frame_id), if not the world
//!     odom0: odom
//!   orientation_mount:   # exact (default) or robot_localization (its yaw-only approximation)
//!     imu0: exact
//!   history_capacity: 512  # most measurements kept for smooth_lagged_data
//!   plausibility:        # physical limits (robot_localization has none): default | none | mapping
//!     odom0: default     # 100 m/s, 35 rad/s, 160 m/s², 100 m position jump
//!     imu0: {max_angular_rate: 10.0, max_acceleration: 50.0}  # the rest default
//!   max_time_jump: 1.0   # s; default max(10·sensor_timeout, 50/frequency)
//!   time_jump_confirmations: 3
//! ```
//!
//! When no sensor has a rejection threshold or a physical limit, the loader warns once
//! ([`ungated_warning`]).

use crate::config::{EstimatorConfig, LateMeasurements};
use crate::control::ControlConfig;
use crate::error::{Error, Result};
use crate::frames::StaticTransform;
use crate::sensor::{Plausibility, SensorConfig, SensorKind};
use crate::state::{StateMask, StateMatrix, StateVector};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use yaml_rust2::{Yaml, YamlLoader};

/// The name of the extra top-level section.
pub const EXTRAS_SECTION: &str = "ekf_fusion";

/// A configuration read from a robot_localization parameter file.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedConfig {
    /// The configuration.
    pub config: EstimatorConfig,
    /// The node whose parameters were used (empty for a flat file).
    pub node: String,
    /// Unknown parameters, one message each.
    pub warnings: Vec<String>,
    /// Parameters that only mean something to the ROS node (queues, tf publishing…) and were
    /// ignored.
    pub ignored: Vec<String>,
    /// Each sensor's topic as the file binds it (`odom0: /wheel/odometry`), by sensor name:
    /// what a bag reader needs to feed the sensor.
    pub topics: std::collections::BTreeMap<String, String>,
}

/// Global parameters that only matter to the ROS node.
const ROS_ONLY: &[&str] = &[
    "use_sim_time",
    "clear_params",
    "filter_type",
    "transform_time_offset",
    "transform_timeout",
    "print_diagnostics",
    "debug",
    "debug_out_file",
    "publish_tf",
    "publish_acceleration",
    "permit_corrected_publication",
    "predict_to_current_time",
    "reset_on_time_jump",
    "disabled_at_startup",
    "base_link_frame_output",
    "stamped_control",
];

/// Parameters that mark a node as the filter's.
const FILTER_KEYS: &[&str] = &[
    "frequency",
    "two_d_mode",
    "world_frame",
    "process_noise_covariance",
    "initial_estimate_covariance",
    "odom0",
    "pose0",
    "twist0",
    "imu0",
];

/// Reads a configuration from the text of a robot_localization YAML file.
///
/// `node` picks the node; otherwise the single node holding filter parameters is used.
///
/// # Errors
/// [`Error::Yaml`] for unparsable text or an ambiguous/missing node; [`Error::Config`] naming
/// the key for a wrong type or size or an invalid value.
pub fn from_ros_yaml(text: &str, node: Option<&str>) -> Result<LoadedConfig> {
    let docs = YamlLoader::load_from_str(text).map_err(|e| Error::Yaml(e.to_string()))?;
    let mut nodes: Vec<(String, &yaml_rust2::yaml::Hash)> = Vec::new();
    let mut extras: Option<&Yaml> = None;
    for doc in &docs {
        let Yaml::Hash(top) = doc else { continue };
        if top
            .keys()
            .any(|k| key_str(k).is_some_and(|k| FILTER_KEYS.contains(&k)))
        {
            nodes.push((String::new(), top));
        }
        for (k, v) in top {
            let Some(name) = key_str(k) else { continue };
            if name == EXTRAS_SECTION {
                extras = Some(v);
                continue;
            }
            if let Yaml::Hash(h) = v {
                match h.get(&Yaml::String("ros__parameters".into())) {
                    Some(Yaml::Hash(p)) => nodes.push((name.to_string(), p)),
                    _ => nodes.push((name.to_string(), h)),
                }
            }
        }
    }
    let (name, params) = pick_node(&nodes, node)?;
    let mut loaded = parse_params(params)?;
    loaded.node = name;
    if let Some(x) = extras {
        apply_extras(&mut loaded.config, x)?;
    }
    loaded.config.validate()?;
    loaded.warnings.extend(ungated_warning(&loaded.config));
    Ok(loaded)
}

/// The warning [`from_ros_yaml`] gives once when no sensor has a Mahalanobis gate or a physical
/// limit (robot_localization's default): then one finite but absurd message moves the estimate
/// without bound. `None` when some sensor is guarded.
pub fn ungated_warning(config: &EstimatorConfig) -> Option<String> {
    let guarded = config.sensors.iter().any(|s| {
        [
            s.pose_threshold,
            s.twist_threshold,
            s.acceleration_threshold,
        ]
        .iter()
        .any(|t| t.is_finite())
            || !s.plausibility.is_none()
    });
    (!guarded && !config.sensors.is_empty()).then(|| {
        "no sensor has a rejection threshold or a physical limit (robot_localization's default): \
         one absurd but finite message (vx = 1e6) is fused as it is; set \
         `<sensor>_twist_rejection_threshold` and the like, or `ekf_fusion: plausibility:`"
            .to_string()
    })
}

/// Applies the `ekf_fusion` section (static transforms, sensor frames) of another YAML text to a
/// configuration — for a robot_localization file kept unchanged.
///
/// # Errors
/// As [`from_ros_yaml`].
pub fn apply_extras_from_str(config: &mut EstimatorConfig, text: &str) -> Result<()> {
    let docs = YamlLoader::load_from_str(text).map_err(|e| Error::Yaml(e.to_string()))?;
    let mut found = false;
    for doc in &docs {
        if let Yaml::Hash(top) = doc
            && let Some(x) = top.get(&Yaml::String(EXTRAS_SECTION.into()))
        {
            apply_extras(config, x)?;
            found = true;
        }
    }
    if !found {
        return Err(Error::Yaml(format!("no `{EXTRAS_SECTION}` section")));
    }
    Ok(())
}

fn pick_node<'a>(
    nodes: &[(String, &'a yaml_rust2::yaml::Hash)],
    wanted: Option<&str>,
) -> Result<(String, &'a yaml_rust2::yaml::Hash)> {
    let names = || {
        nodes
            .iter()
            .map(|(n, _)| {
                if n.is_empty() {
                    "<top level>"
                } else {
                    n.as_str()
                }
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    if let Some(w) = wanted {
        return nodes
            .iter()
            .find(|(n, _)| n == w)
            .map(|(n, p)| (n.clone(), *p))
            .ok_or_else(|| Error::Yaml(format!("no node `{w}` (nodes: {})", names())));
    }
    let filters: Vec<_> = nodes
        .iter()
        .filter(|(_, p)| {
            p.keys()
                .any(|k| key_str(k).is_some_and(|k| FILTER_KEYS.contains(&k)))
        })
        .collect();
    match filters.as_slice() {
        [(n, p)] => Ok((n.clone(), *p)),
        [] => Err(Error::Yaml(format!(
            "no node with filter parameters (nodes: {})",
            names()
        ))),
        many => Err(Error::Yaml(format!(
            "several nodes hold filter parameters ({}); name one",
            many.iter()
                .map(|(n, _)| n.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ))),
    }
}

fn key_str(k: &Yaml) -> Option<&str> {
    match k {
        Yaml::String(s) => Some(s.as_str()),
        _ => None,
    }
}

fn cfg_err(key: &str, reason: impl Into<String>) -> Error {
    Error::Config {
        key: key.into(),
        reason: reason.into(),
    }
}

fn as_f64(key: &str, v: &Yaml) -> Result<f64> {
    match v {
        Yaml::Real(_) => v.as_f64().ok_or_else(|| cfg_err(key, "not a number")),
        Yaml::Integer(i) => Ok(*i as f64),
        other => Err(cfg_err(
            key,
            format!("expected a number, found {}", kind(other)),
        )),
    }
}

fn as_bool(key: &str, v: &Yaml) -> Result<bool> {
    match v {
        Yaml::Boolean(b) => Ok(*b),
        other => Err(cfg_err(
            key,
            format!("expected true or false, found {}", kind(other)),
        )),
    }
}

fn as_string(key: &str, v: &Yaml) -> Result<String> {
    match v {
        Yaml::String(s) => Ok(s.clone()),
        other => Err(cfg_err(
            key,
            format!("expected a string, found {}", kind(other)),
        )),
    }
}

fn as_array<'a>(key: &str, v: &'a Yaml) -> Result<&'a [Yaml]> {
    match v {
        Yaml::Array(a) => Ok(a),
        other => Err(cfg_err(
            key,
            format!("expected a list, found {}", kind(other)),
        )),
    }
}

fn numbers<const N: usize>(key: &str, v: &Yaml) -> Result<[f64; N]> {
    let a = as_array(key, v)?;
    if a.len() != N {
        return Err(cfg_err(
            key,
            format!("expected {N} numbers, found {}", a.len()),
        ));
    }
    let mut out = [0.0; N];
    for (o, y) in out.iter_mut().zip(a) {
        *o = as_f64(key, y)?;
    }
    Ok(out)
}

fn bools<const N: usize>(key: &str, v: &Yaml) -> Result<[bool; N]> {
    let a = as_array(key, v)?;
    if a.len() != N {
        return Err(cfg_err(
            key,
            format!("expected {N} booleans, found {}", a.len()),
        ));
    }
    let mut out = [false; N];
    for (o, y) in out.iter_mut().zip(a) {
        *o = as_bool(key, y)?;
    }
    Ok(out)
}

/// A 15×15 matrix given as 15 (diagonal) or 225 (row-major) numbers.
fn matrix15(key: &str, v: &Yaml) -> Result<StateMatrix> {
    let a = as_array(key, v)?;
    let vals: Vec<f64> = a.iter().map(|y| as_f64(key, y)).collect::<Result<_>>()?;
    match vals.len() {
        15 => Ok(StateMatrix::from_diagonal(&StateVector::from_column_slice(
            &vals,
        ))),
        225 => Ok(StateMatrix::from_row_slice(&vals)),
        n => Err(cfg_err(
            key,
            format!("expected 15 (diagonal) or 225 (full matrix) numbers, found {n}"),
        )),
    }
}

fn kind(v: &Yaml) -> &'static str {
    match v {
        Yaml::Real(_) => "a number",
        Yaml::Integer(_) => "an integer",
        Yaml::String(_) => "a string",
        Yaml::Boolean(_) => "a boolean",
        Yaml::Array(_) => "a list",
        Yaml::Hash(_) => "a mapping",
        Yaml::Alias(_) => "an alias",
        Yaml::Null => "null",
        Yaml::BadValue => "an invalid value",
    }
}

/// `odom0` → (Odometry, "odom0").
fn sensor_name(key: &str) -> Option<SensorKind> {
    let (prefix, kind) = [
        ("odom", SensorKind::Odometry),
        ("pose", SensorKind::Pose),
        ("twist", SensorKind::Twist),
        ("imu", SensorKind::Imu),
    ]
    .into_iter()
    .find(|(p, _)| key.starts_with(p))?;
    let digits = &key[prefix.len()..];
    (!digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit())).then_some(kind)
}

fn parse_params(params: &yaml_rust2::yaml::Hash) -> Result<LoadedConfig> {
    let mut config = EstimatorConfig::default();
    let mut warnings = Vec::new();
    let mut ignored = Vec::new();
    let mut topics = std::collections::BTreeMap::new();
    let mut entries: Vec<(&str, &Yaml)> = Vec::new();
    for (k, v) in params {
        match key_str(k) {
            Some(k) => entries.push((k, v)),
            None => warnings.push(format!("non-string key {k:?} ignored")),
        }
    }
    // Sensors first: `odomN: topic`.
    let mut sensors: Vec<SensorConfig> = entries
        .iter()
        .filter_map(|(k, _)| {
            // robot_localization has no physical limits; the `ekf_fusion` section can add them.
            sensor_name(k)
                .map(|kind| SensorConfig::new(k, kind).with_plausibility(Plausibility::NONE))
        })
        .collect();
    sensors.sort_by(|a, b| a.name.cmp(&b.name));
    let mut sensor_timeout = None;
    let mut odom_frame = None;
    let mut world_frame = None;
    let mut smooth = false;
    let mut history_length = 0.0;
    let mut use_control = false;
    let mut control = ControlConfig::default();
    let mut decel_limits_given = false;
    let mut decel_gains_given = false;
    for &(key, v) in &entries {
        match key {
            "frequency" => config.frequency = as_f64(key, v)?,
            "sensor_timeout" => sensor_timeout = Some(as_f64(key, v)?),
            "two_d_mode" => config.two_d_mode = as_bool(key, v)?,
            "map_frame" => config.frames.map = as_string(key, v)?,
            "odom_frame" => odom_frame = Some(as_string(key, v)?),
            "base_link_frame" => config.frames.base_link = as_string(key, v)?,
            "world_frame" => world_frame = Some(as_string(key, v)?),
            "gravitational_acceleration" => config.gravity = as_f64(key, v)?,
            "smooth_lagged_data" => smooth = as_bool(key, v)?,
            // robot_localization takes the absolute value of a negative history length.
            "history_length" => history_length = as_f64(key, v)?.abs(),
            "process_noise_covariance" => config.process_noise.covariance = matrix15(key, v)?,
            "dynamic_process_noise_covariance" => config.process_noise.dynamic = as_bool(key, v)?,
            "initial_estimate_covariance" => config.initial_covariance = matrix15(key, v)?,
            "initial_state" => {
                config.initial_state = Some(StateVector::from(numbers::<15>(key, v)?));
            }
            "use_control" => use_control = as_bool(key, v)?,
            "control_config" => control.axes = bools::<6>(key, v)?,
            "control_timeout" => control.timeout = as_f64(key, v)?,
            "acceleration_limits" => control.acceleration_limits = numbers::<6>(key, v)?,
            "deceleration_limits" => {
                control.deceleration_limits = numbers::<6>(key, v)?;
                decel_limits_given = true;
            }
            "acceleration_gains" => control.acceleration_gains = numbers::<6>(key, v)?,
            "deceleration_gains" => {
                control.deceleration_gains = numbers::<6>(key, v)?;
                decel_gains_given = true;
            }
            k if ROS_ONLY.contains(&k) => ignored.push(k.to_string()),
            k if sensor_name(k).is_some() => {
                topics.insert(k.to_string(), as_string(k, v)?);
            }
            k => {
                if !sensor_param(k, v, &mut sensors, &mut ignored)? {
                    warnings.push(format!("unknown parameter `{k}` ignored"));
                }
            }
        }
    }
    if !decel_limits_given {
        control.deceleration_limits = control.acceleration_limits;
    }
    if !decel_gains_given {
        control.deceleration_gains = control.acceleration_gains;
    }
    if let Some(f) = odom_frame {
        config.frames.odom = f;
    }
    config.frames.world = world_frame.unwrap_or_else(|| config.frames.odom.clone());
    config.sensor_timeout = sensor_timeout.unwrap_or(1.0 / config.frequency);
    if smooth {
        config.late_measurements = LateMeasurements::Smooth {
            history_length,
            capacity: 512,
        };
    }
    if use_control {
        config.control = Some(control);
    }
    config.sensors = sensors;
    Ok(LoadedConfig {
        config,
        node: String::new(),
        warnings,
        ignored,
        topics,
    })
}

/// Handles `<sensor>_<param>`; `Ok(false)` when the key is not a sensor parameter.
fn sensor_param(
    key: &str,
    v: &Yaml,
    sensors: &mut [SensorConfig],
    ignored: &mut Vec<String>,
) -> Result<bool> {
    let Some((name, param)) = key.split_once('_') else {
        return Ok(false);
    };
    if sensor_name(name).is_none() {
        return Ok(false);
    }
    let Some(s) = sensors.iter_mut().find(|s| s.name == name) else {
        return Err(cfg_err(
            key,
            format!("parameter for sensor `{name}`, which is not declared (`{name}: <topic>`)"),
        ));
    };
    let kind = s.kind;
    match (param, kind) {
        ("config", _) => s.flags = StateMask(bools::<15>(key, v)?),
        ("differential", _) => s.differential = as_bool(key, v)?,
        ("relative", _) => s.relative = as_bool(key, v)?,
        ("pose_rejection_threshold", SensorKind::Odometry | SensorKind::Imu) => {
            s.pose_threshold = as_f64(key, v)?
        }
        ("twist_rejection_threshold", SensorKind::Odometry | SensorKind::Imu)
        | ("angular_velocity_rejection_threshold", SensorKind::Imu) => {
            s.twist_threshold = as_f64(key, v)?
        }
        ("rejection_threshold", SensorKind::Pose) => s.pose_threshold = as_f64(key, v)?,
        ("rejection_threshold", SensorKind::Twist) => s.twist_threshold = as_f64(key, v)?,
        ("linear_acceleration_rejection_threshold", SensorKind::Imu) => {
            s.acceleration_threshold = as_f64(key, v)?
        }
        ("remove_gravitational_acceleration", SensorKind::Imu) => {
            s.remove_gravity = as_bool(key, v)?
        }
        ("queue_size" | "nodelay" | "pose_use_child_frame", _) => ignored.push(key.to_string()),
        _ => return Ok(false),
    }
    Ok(true)
}

fn apply_extras(config: &mut EstimatorConfig, extras: &Yaml) -> Result<()> {
    let Yaml::Hash(h) = extras else {
        return Err(cfg_err(EXTRAS_SECTION, "expected a mapping"));
    };
    for (k, v) in h {
        let key = key_str(k).unwrap_or("");
        match key {
            "static_transforms" => {
                for (i, t) in as_array(key, v)?.iter().enumerate() {
                    config
                        .transforms
                        .push(parse_transform(&format!("{key}[{i}]"), t)?);
                }
            }
            "sensor_frames" | "reference_frames" => {
                let Yaml::Hash(map) = v else {
                    return Err(cfg_err(key, "expected a mapping sensor: frame"));
                };
                for (sk, fv) in map {
                    let sname = key_str(sk).unwrap_or("");
                    let fkey = format!("{key}.{sname}");
                    let frame = as_string(&fkey, fv)?;
                    let s = config
                        .sensors
                        .iter_mut()
                        .find(|s| s.name == sname)
                        .ok_or_else(|| cfg_err(&fkey, "no such sensor"))?;
                    if key == "sensor_frames" {
                        s.frame = Some(frame);
                    } else {
                        s.reference_frame = Some(frame);
                    }
                }
            }
            "orientation_mount" => {
                let Yaml::Hash(map) = v else {
                    return Err(cfg_err(
                        key,
                        "expected a mapping sensor: exact | robot_localization",
                    ));
                };
                for (sk, mv) in map {
                    let sname = key_str(sk).unwrap_or("");
                    let mkey = format!("{key}.{sname}");
                    let mode = match as_string(&mkey, mv)?.as_str() {
                        "exact" => crate::sensor::OrientationMount::Exact,
                        "robot_localization" => crate::sensor::OrientationMount::RobotLocalization,
                        other => {
                            return Err(cfg_err(
                                &mkey,
                                format!("`{other}` is not `exact` or `robot_localization`"),
                            ));
                        }
                    };
                    config
                        .sensors
                        .iter_mut()
                        .find(|s| s.name == sname)
                        .ok_or_else(|| cfg_err(&mkey, "no such sensor"))?
                        .orientation_mount = mode;
                }
            }
            "plausibility" => {
                let Yaml::Hash(map) = v else {
                    return Err(cfg_err(
                        key,
                        "expected a mapping sensor: default | none | {max_speed: …}",
                    ));
                };
                for (sk, lv) in map {
                    let sname = key_str(sk).unwrap_or("");
                    let lkey = format!("{key}.{sname}");
                    let limits = parse_plausibility(&lkey, lv)?;
                    config
                        .sensors
                        .iter_mut()
                        .find(|s| s.name == sname)
                        .ok_or_else(|| cfg_err(&lkey, "no such sensor"))?
                        .plausibility = limits;
                }
            }
            "max_time_jump" => config.time_guard.max_jump = Some(as_f64(key, v)?),
            "time_jump_confirmations" => {
                config.time_guard.confirmations = match v {
                    Yaml::Integer(n) if *n >= 2 => *n as usize,
                    _ => return Err(cfg_err(key, "expected an integer of at least 2")),
                };
            }
            "history_capacity" => {
                let n = match v {
                    Yaml::Integer(n) if *n > 0 => *n as usize,
                    _ => return Err(cfg_err(key, "expected a positive integer")),
                };
                if let LateMeasurements::Smooth { capacity, .. } = &mut config.late_measurements {
                    *capacity = n;
                }
            }
            other => return Err(cfg_err(&format!("{EXTRAS_SECTION}.{other}"), "unknown key")),
        }
    }
    Ok(())
}

/// `default`, `none`, or a mapping of limits over the default (`max_speed`,
/// `max_angular_rate`, `max_acceleration`, `max_position_jump`; `.inf` turns one off).
fn parse_plausibility(key: &str, v: &Yaml) -> Result<Plausibility> {
    match v {
        Yaml::String(s) if s == "default" => Ok(Plausibility::default()),
        Yaml::String(s) if s == "none" => Ok(Plausibility::NONE),
        Yaml::Hash(h) => {
            let mut p = Plausibility::default();
            for (k, lv) in h {
                let name = key_str(k).unwrap_or("");
                let lkey = format!("{key}.{name}");
                let value = as_f64(&lkey, lv)?;
                match name {
                    "max_speed" => p.max_speed = value,
                    "max_angular_rate" => p.max_angular_rate = value,
                    "max_acceleration" => p.max_acceleration = value,
                    "max_position_jump" => p.max_position_jump = value,
                    _ => return Err(cfg_err(&lkey, "unknown limit")),
                }
            }
            Ok(p)
        }
        _ => Err(cfg_err(
            key,
            "expected `default`, `none` or a mapping of limits",
        )),
    }
}

fn parse_transform(key: &str, v: &Yaml) -> Result<StaticTransform> {
    let Yaml::Hash(h) = v else {
        return Err(cfg_err(
            key,
            "expected a mapping with parent, child, translation, rpy",
        ));
    };
    let get = |name: &str| h.get(&Yaml::String(name.into()));
    let parent = as_string(
        &format!("{key}.parent"),
        get("parent").unwrap_or(&Yaml::Null),
    )?;
    let child = as_string(&format!("{key}.child"), get("child").unwrap_or(&Yaml::Null))?;
    let xyz = match get("translation") {
        Some(t) => numbers::<3>(&format!("{key}.translation"), t)?,
        None => [0.0; 3],
    };
    let rotation = match (get("rpy"), get("quaternion")) {
        (Some(r), None) => {
            let [roll, pitch, yaw] = numbers::<3>(&format!("{key}.rpy"), r)?;
            UnitQuaternion::from_euler_angles(roll, pitch, yaw)
        }
        (None, Some(q)) => {
            let [x, y, z, w] = numbers::<4>(&format!("{key}.quaternion"), q)?;
            let q = Quaternion::new(w, x, y, z);
            if !(q.norm().is_finite() && q.norm() > 1e-9) {
                return Err(cfg_err(
                    &format!("{key}.quaternion"),
                    "zero or non-finite quaternion",
                ));
            }
            UnitQuaternion::from_quaternion(q)
        }
        (None, None) => UnitQuaternion::identity(),
        (Some(_), Some(_)) => return Err(cfg_err(key, "give rpy or quaternion, not both")),
    };
    if xyz.iter().any(|v| !v.is_finite()) || rotation.coords.iter().any(|v| !v.is_finite()) {
        return Err(cfg_err(key, "values must be finite"));
    }
    Ok(StaticTransform {
        parent,
        child,
        transform: Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), rotation),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_NODES: &str = r#"
filter_node:
  ros__parameters:
    frequency: 50
    two_d_mode: true
    odom0: /wheel/odom
    odom0_config: [false, false, false, false, false, false,
                   true, true, false, false, false, true,
                   false, false, false]
    odom0_twist_rejection_threshold: 3.0
    odom0_queue_size: 10
    imu0: /imu
    imu0_config: [false, false, false, false, false, true,
                  false, false, false, false, false, true,
                  true, false, false]
    imu0_remove_gravitational_acceleration: true
    process_noise_covariance: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
    smooth_lagged_data: true
    history_length: -0.5
    mystery_knob: 3
tester:
  ros__parameters:
    final_x: 1.0
ekf_fusion:
  static_transforms:
    - {parent: base_link, child: imu_link, translation: [0.1, 0, 0.2], rpy: [0, 0, 1.0]}
  sensor_frames:
    imu0: imu_link
  orientation_mount:
    imu0: robot_localization
"#;

    #[test]
    fn picks_the_filter_node_and_reads_everything() {
        let l = from_ros_yaml(TWO_NODES, None).unwrap();
        assert_eq!(l.node, "filter_node");
        let c = &l.config;
        assert_eq!(c.frequency, 50.0);
        assert!((c.sensor_timeout - 0.02).abs() < 1e-15);
        assert!(c.two_d_mode);
        assert_eq!(c.sensors.len(), 2);
        let odom = &c.sensors[1];
        assert_eq!(odom.name, "odom0");
        assert_eq!(odom.kind, SensorKind::Odometry);
        assert!(odom.flags.contains(6) && odom.flags.contains(7) && odom.flags.contains(11));
        assert_eq!(odom.flags.count(), 3);
        assert_eq!(odom.twist_threshold, 3.0);
        let imu = &c.sensors[0];
        assert!(imu.remove_gravity);
        assert_eq!(imu.frame.as_deref(), Some("imu_link"));
        assert_eq!(
            imu.orientation_mount,
            crate::sensor::OrientationMount::RobotLocalization
        );
        assert_eq!(c.process_noise.covariance[(14, 14)], 15.0);
        assert_eq!(
            c.late_measurements,
            LateMeasurements::Smooth {
                history_length: 0.5,
                capacity: 512
            }
        );
        assert_eq!(c.transforms.len(), 1);
        assert_eq!(l.warnings.len(), 1);
        assert!(l.warnings[0].contains("mystery_knob"));
        assert!(l.ignored.contains(&"odom0_queue_size".to_string()));
    }

    #[test]
    fn errors_name_the_key() {
        let bad = TWO_NODES.replace("frequency: 50", "frequency: fast");
        match from_ros_yaml(&bad, None) {
            Err(Error::Config { key, .. }) => assert_eq!(key, "frequency"),
            other => panic!("{other:?}"),
        }
        let bad = TWO_NODES.replace(
            "[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]",
            "[1, 2]",
        );
        match from_ros_yaml(&bad, None) {
            Err(Error::Config { key, reason }) => {
                assert_eq!(key, "process_noise_covariance");
                assert!(reason.contains("found 2"));
            }
            other => panic!("{other:?}"),
        }
        let bad = TWO_NODES.replace("true, true, false, false, false, true,\n", "true,\n");
        match from_ros_yaml(&bad, None) {
            Err(Error::Config { key, .. }) => assert_eq!(key, "odom0_config"),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            from_ros_yaml(TWO_NODES, Some("nobody")),
            Err(Error::Yaml(_))
        ));
        assert!(matches!(from_ros_yaml("a: [", None), Err(Error::Yaml(_))));
    }
}
