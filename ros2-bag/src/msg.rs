//! The ROS 2 messages a mobile robot's run is made of, field for field as their `.msg` files
//! define them (Humble and later), with their CDR encoding and the `ros2msg` schema text rosbag2
//! stores beside them.
//!
//! Units and frames are ROS's (REP-103/105): SI, radians, `x` forward, `y` left, `z` up;
//! covariances row-major, in the order of the message's own fields.

use crate::cdr::{Reader, Writer};
use crate::error::CdrError;

/// A type that is CDR-encoded as part of a message.
pub trait Cdr: Sized {
    /// Appends the fields.
    fn encode(&self, w: &mut Writer);
    /// Reads the fields.
    ///
    /// # Errors
    /// [`CdrError`] for truncated or malformed data.
    fn decode(r: &mut Reader) -> Result<Self, CdrError>;
}

/// A top-level message: its ROS 2 type name and its `ros2msg` schema.
pub trait Message: Cdr {
    /// The type as rosbag2 names it, `package/msg/Type`.
    const TYPE: &'static str;

    /// The `ros2msg` schema: the message's definition, then each type it uses after a line of
    /// 80 `=` and `MSG: package/Type` (rosbag2's and Foxglove's format).
    fn definition() -> String;

    /// The message as a CDR payload (little-endian, encapsulation header included).
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::with_capacity(256);
        self.encode(&mut w);
        w.into_bytes()
    }

    /// A message from a CDR payload.
    ///
    /// # Errors
    /// [`CdrError`] for a payload that is truncated, malformed, or longer than the message.
    fn from_cdr(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = Reader::new(data)?;
        let m = Self::decode(&mut r)?;
        // Up to 3 bytes of final padding are allowed (some writers pad to 4).
        if r.remaining() > 3 {
            return Err(CdrError::new(
                data.len() - r.remaining(),
                format!("{} bytes after the end of the message", r.remaining()),
            ));
        }
        Ok(m)
    }
}

/// Implements [`Cdr`] for a struct whose fields are encoded in order, each by its kind: `msg`
/// (a nested [`Cdr`] type), a primitive (`f64`, `f32`, `u32`, `i32`, `u8`), `string`, `bytes`
/// (`uint8[]`), `array` (`float64[N]`), `f64seq` (`float64[]`), `strings` (`string[]`) or
/// `seq` (a sequence of a nested type). Struct expressions evaluate their fields in the order
/// written, so decoding reads them in the declared order.
macro_rules! cdr_struct {
    ($ty:ident { $($field:ident: $kind:ident),* $(,)? }) => {
        impl Cdr for $ty {
            fn encode(&self, w: &mut Writer) {
                $( cdr_field!(encode $kind, w, self.$field); )*
            }
            fn decode(r: &mut Reader) -> Result<Self, CdrError> {
                Ok(Self { $( $field: cdr_field!(decode $kind, r), )* })
            }
        }
    };
}

/// One field of [`cdr_struct!`].
macro_rules! cdr_field {
    (encode msg, $w:ident, $v:expr) => {
        $v.encode($w)
    };
    (decode msg, $r:ident) => {
        Cdr::decode($r)?
    };
    (encode string, $w:ident, $v:expr) => {
        $w.string(&$v)
    };
    (decode string, $r:ident) => {
        $r.string()?
    };
    (encode bytes, $w:ident, $v:expr) => {
        $w.bytes(&$v)
    };
    (decode bytes, $r:ident) => {
        $r.bytes()?
    };
    (encode array, $w:ident, $v:expr) => {
        $w.f64_array(&$v)
    };
    (decode array, $r:ident) => {
        $r.f64_array()?
    };
    (encode f64seq, $w:ident, $v:expr) => {
        $w.f64_seq(&$v)
    };
    (decode f64seq, $r:ident) => {
        $r.f64_seq()?
    };
    (encode strings, $w:ident, $v:expr) => {{
        $w.sequence_len($v.len());
        for x in &$v {
            $w.string(x);
        }
    }};
    (decode strings, $r:ident) => {{
        let n = $r.sequence_len(4)?;
        (0..n).map(|_| $r.string()).collect::<Result<_, _>>()?
    }};
    (encode seq, $w:ident, $v:expr) => {{
        $w.sequence_len($v.len());
        for x in &$v {
            x.encode($w);
        }
    }};
    (decode seq, $r:ident) => {{
        let n = $r.sequence_len(4)?;
        (0..n).map(|_| Cdr::decode($r)).collect::<Result<_, _>>()?
    }};
    (encode $prim:ident, $w:ident, $v:expr) => {
        $w.$prim($v)
    };
    (decode $prim:ident, $r:ident) => {
        $r.$prim()?
    };
}

const SEPARATOR: &str =
    "================================================================================";

fn schema(own: &str, deps: &[(&str, &str)]) -> String {
    let mut s = own.to_string();
    for (name, def) in deps {
        s.push_str(SEPARATOR);
        s.push_str("\nMSG: ");
        s.push_str(name);
        s.push('\n');
        s.push_str(def);
    }
    s
}

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = (
    "std_msgs/Header",
    "builtin_interfaces/Time stamp\nstring frame_id\n",
);
const VECTOR3: (&str, &str) = ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n");
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) = (
    "geometry_msgs/Quaternion",
    "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
);
const POSE: (&str, &str) = (
    "geometry_msgs/Pose",
    "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
);
const POSE_COV: (&str, &str) = (
    "geometry_msgs/PoseWithCovariance",
    "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
);
const TWIST: (&str, &str) = (
    "geometry_msgs/Twist",
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
);
const TWIST_COV: (&str, &str) = (
    "geometry_msgs/TwistWithCovariance",
    "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
);
const POSE_STAMPED: (&str, &str) = (
    "geometry_msgs/PoseStamped",
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
);
const TRANSFORM: (&str, &str) = (
    "geometry_msgs/Transform",
    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
);
const TRANSFORM_STAMPED: (&str, &str) = (
    "geometry_msgs/TransformStamped",
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
);
const ACKERMANN: (&str, &str) = (
    "ackermann_msgs/AckermannDrive",
    "float32 steering_angle\nfloat32 steering_angle_velocity\nfloat32 speed\nfloat32 acceleration\nfloat32 jerk\n",
);
const KEY_VALUE: (&str, &str) = ("diagnostic_msgs/KeyValue", "string key\nstring value\n");
const DIAGNOSTIC_STATUS: (&str, &str) = (
    "diagnostic_msgs/DiagnosticStatus",
    "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
);

/// `builtin_interfaces/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, PartialOrd, Ord, Hash)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0 ≤ nanosec < 10⁹`.
    pub nanosec: u32,
}

impl Time {
    /// The time `t` seconds (rounded to the nanosecond; clamped to the `int32` seconds range,
    /// NaN as 0).
    pub fn from_secs_f64(t: f64) -> Self {
        let ns = if t.is_nan() {
            0
        } else {
            (t * 1e9)
                .round()
                .clamp(i32::MIN as f64 * 1e9, i32::MAX as f64 * 1e9) as i64
        };
        Self::from_nanos(ns)
    }

    /// The time `ns` nanoseconds (clamped to the `int32` seconds range).
    pub fn from_nanos(ns: i64) -> Self {
        let sec = ns.div_euclid(1_000_000_000);
        let nanosec = ns.rem_euclid(1_000_000_000) as u32;
        Self {
            sec: sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
            nanosec,
        }
    }

    /// Seconds as `f64`.
    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// Nanoseconds.
    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }
}

cdr_struct!(Time {
    sec: i32,
    nanosec: u32
});

/// `std_msgs/Header`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    /// Time of the data.
    pub stamp: Time,
    /// Frame the data is expressed in.
    pub frame_id: String,
}

impl Header {
    /// A header at `t` seconds in `frame`.
    pub fn new(t: f64, frame: &str) -> Self {
        Self {
            stamp: Time::from_secs_f64(t),
            frame_id: frame.to_string(),
        }
    }
}

cdr_struct!(Header {
    stamp: msg,
    frame_id: string
});

/// `geometry_msgs/Vector3` (also `Point`: the same three `float64`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl Vector3 {
    /// `(x, y, z)`.
    pub const fn new(x: f64, y: f64, z: f64) -> Self {
        Self { x, y, z }
    }
}

cdr_struct!(Vector3 {
    x: f64,
    y: f64,
    z: f64
});

/// `geometry_msgs/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Quaternion {
    /// No rotation.
    pub const IDENTITY: Quaternion = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };

    /// A rotation of `yaw` radians about z.
    pub fn from_yaw(yaw: f64) -> Self {
        let (s, c) = (0.5 * yaw).sin_cos();
        Self {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }

    /// The rotation about z of a (normalised) quaternion.
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y))
            .atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
}

cdr_struct!(Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64
});

/// `geometry_msgs/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// Position (m).
    pub position: Vector3,
    /// Orientation.
    pub orientation: Quaternion,
}

cdr_struct!(Pose {
    position: msg,
    orientation: msg
});

/// `geometry_msgs/PoseWithCovariance`: covariance of (x, y, z, roll, pitch, yaw), row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// 6×6 covariance, row-major.
    pub covariance: [f64; 36],
}

impl Default for PoseWithCovariance {
    fn default() -> Self {
        Self {
            pose: Pose::default(),
            covariance: [0.0; 36],
        }
    }
}

cdr_struct!(PoseWithCovariance {
    pose: msg,
    covariance: array
});

/// `geometry_msgs/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity (m/s).
    pub linear: Vector3,
    /// Angular velocity (rad/s).
    pub angular: Vector3,
}

cdr_struct!(Twist {
    linear: msg,
    angular: msg
});

/// `geometry_msgs/TwistWithCovariance`: covariance of (vx, vy, vz, ωx, ωy, ωz), row-major.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwistWithCovariance {
    /// The twist.
    pub twist: Twist,
    /// 6×6 covariance, row-major.
    pub covariance: [f64; 36],
}

impl Default for TwistWithCovariance {
    fn default() -> Self {
        Self {
            twist: Twist::default(),
            covariance: [0.0; 36],
        }
    }
}

cdr_struct!(TwistWithCovariance {
    twist: msg,
    covariance: array
});

/// `nav_msgs/Odometry`: pose in `header.frame_id`, twist in `child_frame_id`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Odometry {
    /// Stamp and the pose's frame.
    pub header: Header,
    /// The twist's frame (the body).
    pub child_frame_id: String,
    /// Pose with covariance.
    pub pose: PoseWithCovariance,
    /// Twist with covariance.
    pub twist: TwistWithCovariance,
}

cdr_struct!(Odometry {
    header: msg,
    child_frame_id: string,
    pose: msg,
    twist: msg
});

impl Message for Odometry {
    const TYPE: &'static str = "nav_msgs/msg/Odometry";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
            &[
                HEADER, TIME, POSE_COV, POSE, POINT, QUATERNION, TWIST_COV, TWIST, VECTOR3,
            ],
        )
    }
}

/// `geometry_msgs/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Pose with covariance.
    pub pose: PoseWithCovariance,
}

cdr_struct!(PoseWithCovarianceStamped {
    header: msg,
    pose: msg
});

impl Message for PoseWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseWithCovarianceStamped";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
            &[HEADER, TIME, POSE_COV, POSE, POINT, QUATERNION],
        )
    }
}

/// `geometry_msgs/TwistWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TwistWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Twist with covariance.
    pub twist: TwistWithCovariance,
}

cdr_struct!(TwistWithCovarianceStamped {
    header: msg,
    twist: msg
});

impl Message for TwistWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/msg/TwistWithCovarianceStamped";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\ngeometry_msgs/TwistWithCovariance twist\n",
            &[HEADER, TIME, TWIST_COV, TWIST, VECTOR3],
        )
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

cdr_struct!(PoseStamped {
    header: msg,
    pose: msg
});

impl Message for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";
    fn definition() -> String {
        schema(POSE_STAMPED.1, &[HEADER, TIME, POSE, POINT, QUATERNION])
    }
}

/// `nav_msgs/Path`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Path {
    /// Stamp and frame.
    pub header: Header,
    /// The poses.
    pub poses: Vec<PoseStamped>,
}

cdr_struct!(Path {
    header: msg,
    poses: seq
});

impl Message for Path {
    const TYPE: &'static str = "nav_msgs/msg/Path";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
            &[HEADER, TIME, POSE_STAMPED, POSE, POINT, QUATERNION],
        )
    }
}

/// `sensor_msgs/Imu`. A covariance whose first entry is −1 marks that part absent.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Imu {
    /// Stamp and the IMU's frame.
    pub header: Header,
    /// Orientation.
    pub orientation: Quaternion,
    /// Its covariance (roll, pitch, yaw), row-major.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity (rad/s).
    pub angular_velocity: Vector3,
    /// Its covariance.
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force (m/s², +g up at rest).
    pub linear_acceleration: Vector3,
    /// Its covariance.
    pub linear_acceleration_covariance: [f64; 9],
}

cdr_struct!(Imu {
    header: msg,
    orientation: msg,
    orientation_covariance: array,
    angular_velocity: msg,
    angular_velocity_covariance: array,
    linear_acceleration: msg,
    linear_acceleration_covariance: array
});

impl Message for Imu {
    const TYPE: &'static str = "sensor_msgs/msg/Imu";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
            &[HEADER, TIME, QUATERNION, VECTOR3],
        )
    }
}

/// `sensor_msgs/Image`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Image {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// Rows.
    pub height: u32,
    /// Columns.
    pub width: u32,
    /// Pixel encoding (`mono8`, `rgb8`, `bgr8`, `mono16`, …).
    pub encoding: String,
    /// 1 when multi-byte pixels are big-endian.
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    /// `step × height` bytes.
    pub data: Vec<u8>,
}

cdr_struct!(Image {
    header: msg,
    height: u32,
    width: u32,
    encoding: string,
    is_bigendian: u8,
    step: u32,
    data: bytes
});

impl Message for Image {
    const TYPE: &'static str = "sensor_msgs/msg/Image";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[HEADER, TIME],
        )
    }
}

/// `sensor_msgs/CompressedImage` (`format`: `jpeg`, `png`, or image_transport's
/// `mono8; jpeg compressed mono8`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CompressedImage {
    /// Stamp and the camera's optical frame.
    pub header: Header,
    /// The compression format.
    pub format: String,
    /// The compressed image.
    pub data: Vec<u8>,
}

cdr_struct!(CompressedImage {
    header: msg,
    format: string,
    data: bytes
});

impl Message for CompressedImage {
    const TYPE: &'static str = "sensor_msgs/msg/CompressedImage";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\nstring format\nuint8[] data\n",
            &[HEADER, TIME],
        )
    }
}

/// `sensor_msgs/JointState` (wheel encoders as ros2_control's joint state broadcaster
/// publishes them: position in radians).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Stamp.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions (rad or m).
    pub position: Vec<f64>,
    /// Velocities.
    pub velocity: Vec<f64>,
    /// Efforts.
    pub effort: Vec<f64>,
}

cdr_struct!(JointState {
    header: msg,
    name: strings,
    position: f64seq,
    velocity: f64seq,
    effort: f64seq
});

impl Message for JointState {
    const TYPE: &'static str = "sensor_msgs/msg/JointState";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
            &[HEADER, TIME],
        )
    }
}

/// `geometry_msgs/TransformStamped`: the pose of `child_frame_id` in `header.frame_id`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// Stamp and parent frame.
    pub header: Header,
    /// Child frame.
    pub child_frame_id: String,
    /// Translation (m).
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

cdr_struct!(TransformStamped {
    header: msg,
    child_frame_id: string,
    translation: msg,
    rotation: msg
});

/// `tf2_msgs/TFMessage` (`/tf`, `/tf_static`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

cdr_struct!(TfMessage { transforms: seq });

impl Message for TfMessage {
    const TYPE: &'static str = "tf2_msgs/msg/TFMessage";
    fn definition() -> String {
        schema(
            "geometry_msgs/TransformStamped[] transforms\n",
            &[
                TRANSFORM_STAMPED,
                HEADER,
                TIME,
                TRANSFORM,
                VECTOR3,
                QUATERNION,
            ],
        )
    }
}

/// `ackermann_msgs/AckermannDriveStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct AckermannDriveStamped {
    /// Stamp and frame.
    pub header: Header,
    /// Front-wheel steering angle (rad, positive left).
    pub steering_angle: f32,
    /// Steering angle velocity (rad/s).
    pub steering_angle_velocity: f32,
    /// Speed (m/s).
    pub speed: f32,
    /// Acceleration (m/s²).
    pub acceleration: f32,
    /// Jerk (m/s³).
    pub jerk: f32,
}

cdr_struct!(AckermannDriveStamped {
    header: msg,
    steering_angle: f32,
    steering_angle_velocity: f32,
    speed: f32,
    acceleration: f32,
    jerk: f32
});

impl Message for AckermannDriveStamped {
    const TYPE: &'static str = "ackermann_msgs/msg/AckermannDriveStamped";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\nackermann_msgs/AckermannDrive drive\n",
            &[HEADER, TIME, ACKERMANN],
        )
    }
}

/// `diagnostic_msgs/DiagnosticStatus` level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Level {
    /// `OK` (0).
    #[default]
    Ok,
    /// `WARN` (1).
    Warn,
    /// `ERROR` (2).
    Error,
    /// `STALE` (3).
    Stale,
}

/// `diagnostic_msgs/DiagnosticStatus`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticStatus {
    /// Level.
    pub level: Level,
    /// Name of the component (`ekf`, `nmpc`, `pcu`).
    pub name: String,
    /// A human-readable summary.
    pub message: String,
    /// The hardware it concerns.
    pub hardware_id: String,
    /// Named values.
    pub values: Vec<(String, String)>,
}

impl Cdr for DiagnosticStatus {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self.level {
            Level::Ok => 0,
            Level::Warn => 1,
            Level::Error => 2,
            Level::Stale => 3,
        });
        w.string(&self.name);
        w.string(&self.message);
        w.string(&self.hardware_id);
        w.sequence_len(self.values.len());
        for (k, v) in &self.values {
            w.string(k);
            w.string(v);
        }
    }
    fn decode(r: &mut Reader) -> Result<Self, CdrError> {
        let at = r.position();
        let level = match r.u8()? {
            0 => Level::Ok,
            1 => Level::Warn,
            2 => Level::Error,
            3 => Level::Stale,
            v => {
                return Err(CdrError::new(
                    at,
                    format!("diagnostic level {v} is not 0–3"),
                ));
            }
        };
        let name = r.string()?;
        let message = r.string()?;
        let hardware_id = r.string()?;
        let n = r.sequence_len(8)?;
        let values = (0..n)
            .map(|_| Ok((r.string()?, r.string()?)))
            .collect::<Result<_, CdrError>>()?;
        Ok(Self {
            level,
            name,
            message,
            hardware_id,
            values,
        })
    }
}

/// `diagnostic_msgs/DiagnosticArray`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// One status per component.
    pub status: Vec<DiagnosticStatus>,
}

cdr_struct!(DiagnosticArray {
    header: msg,
    status: seq
});

impl Message for DiagnosticArray {
    const TYPE: &'static str = "diagnostic_msgs/msg/DiagnosticArray";
    fn definition() -> String {
        schema(
            "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n",
            &[HEADER, TIME, DIAGNOSTIC_STATUS, KEY_VALUE],
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `std_msgs/Header`-led message laid out byte by byte as the ROS 2 CDR rules give it.
    #[test]
    fn odometry_layout() {
        let m = Odometry {
            header: Header::new(1.5, "odom"),
            child_frame_id: "base_link".into(),
            ..Odometry::default()
        };
        let b = m.to_cdr();
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&b[12..16], &5u32.to_le_bytes());
        assert_eq!(&b[16..21], b"odom\0");
        // child_frame_id at 24 (aligned to 4 from the payload start 4 → offset 20 + pad 3).
        assert_eq!(&b[24..28], &10u32.to_le_bytes());
        assert_eq!(&b[28..38], b"base_link\0");
        // The pose's first float64 at payload offset 40 (byte 44).
        assert_eq!(b.len(), 44 + (3 + 4 + 36 + 6 + 36) * 8);
        assert_eq!(Odometry::from_cdr(&b).unwrap(), m);
    }

    #[test]
    fn time_conversions() {
        let t = Time::from_secs_f64(-1.25);
        assert_eq!((t.sec, t.nanosec), (-2, 750_000_000));
        assert!((t.as_secs_f64() + 1.25).abs() < 1e-12);
        assert_eq!(Time::from_secs_f64(f64::NAN), Time::default());
        assert_eq!(Time::from_secs_f64(1e300).sec, i32::MAX);
    }

    #[test]
    fn schemas_list_their_dependencies() {
        let d = Odometry::definition();
        assert!(d.starts_with("std_msgs/Header header\n"));
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Twist",
        ] {
            assert!(d.contains(&format!("MSG: {dep}\n")), "{dep}");
        }
        assert!(TfMessage::definition().contains("MSG: geometry_msgs/Transform\n"));
    }
}
