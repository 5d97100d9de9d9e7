//! rosbag2's MCAP files: profile `ros2`, one channel per topic with its `ros2msg` schema, CDR
//! messages, log time in nanoseconds.

use crate::error::BagError;
use crate::msg::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// The QoS rosbag2 records for a latched topic (`/tf_static`): transient-local durability, so
/// `ros2 bag play` republishes it to late subscribers. (Humble's YAML layout.)
pub const LATCHED_QOS: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n";

/// Writes a rosbag2-compatible MCAP file.
///
/// ```
/// use ros2_bag::bag::{BagWriter, read_bag};
/// use ros2_bag::msg::{Header, Odometry};
///
/// let path = std::env::temp_dir().join(format!("ros2-bag-doc-{}.mcap", std::process::id()));
/// let mut bag = BagWriter::create(&path)?;
/// let mut odom = Odometry { header: Header::new(0.5, "odom"), ..Odometry::default() };
/// odom.child_frame_id = "base_link".into();
/// odom.twist.twist.linear.x = 1.0;
/// bag.write("/odometry/filtered", 0.5, &odom)?;
/// bag.finish()?;
///
/// let read = read_bag(&path)?;
/// let back: Vec<(f64, Odometry)> = read.decode("/odometry/filtered")?;
/// assert_eq!(back, vec![(0.5, odom)]);
/// # std::fs::remove_file(&path).ok();
/// # Ok::<(), ros2_bag::BagError>(())
/// ```
pub struct BagWriter<W: Write + Seek> {
    mcap: mcap::Writer<W>,
    path: String,
    /// topic → (channel id, type, next sequence number).
    channels: BTreeMap<String, (u16, &'static str, u32)>,
    /// type → schema id.
    schemas: BTreeMap<&'static str, u16>,
}

impl<W: Write + Seek> std::fmt::Debug for BagWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("path", &self.path)
            .field("topics", &self.channels.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}

impl BagWriter<BufWriter<File>> {
    /// Creates (or truncates) the file at `path`.
    ///
    /// # Errors
    /// [`BagError::Io`] when the file cannot be created, [`BagError::Write`] when the MCAP
    /// header cannot be written.
    pub fn create(path: impl AsRef<Path>) -> Result<Self, BagError> {
        let path = path.as_ref();
        let name = path.display().to_string();
        let file = File::create(path).map_err(|source| BagError::Io {
            path: name.clone(),
            source,
        })?;
        Self::new(BufWriter::new(file), &name)
    }
}

impl<W: Write + Seek> BagWriter<W> {
    /// A bag written to `out`; `name` is used in errors.
    ///
    /// # Errors
    /// [`BagError::Write`] when the MCAP header cannot be written.
    pub fn new(out: W, name: &str) -> Result<Self, BagError> {
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("ros2-bag ", env!("CARGO_PKG_VERSION")));
        let mcap = options.create(out).map_err(|e| BagError::Write {
            path: name.to_string(),
            reason: e.to_string(),
        })?;
        Ok(Self {
            mcap,
            path: name.to_string(),
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
        })
    }

    fn err(&self, e: impl std::fmt::Display) -> BagError {
        BagError::Write {
            path: self.path.clone(),
            reason: e.to_string(),
        }
    }

    /// Declares `topic` for messages of type `M` with the given rosbag2 QoS YAML (see
    /// [`LATCHED_QOS`]); [`BagWriter::write`] declares a topic with default QoS on its first
    /// message.
    ///
    /// # Errors
    /// [`BagError::WrongType`] if the topic was declared with another type, [`BagError::Write`].
    pub fn declare<M: Message>(&mut self, topic: &str, qos: Option<&str>) -> Result<u16, BagError> {
        if let Some((id, ty, _)) = self.channels.get(topic) {
            if *ty != M::TYPE {
                return Err(BagError::WrongType {
                    topic: topic.into(),
                    expected: (*ty).into(),
                    found: M::TYPE.into(),
                });
            }
            return Ok(*id);
        }
        let schema = match self.schemas.get(M::TYPE) {
            Some(id) => *id,
            None => {
                let id = self
                    .mcap
                    .add_schema(M::TYPE, "ros2msg", M::definition().as_bytes())
                    .map_err(|e| self.err(e))?;
                self.schemas.insert(M::TYPE, id);
                id
            }
        };
        let mut metadata = BTreeMap::new();
        if let Some(q) = qos {
            metadata.insert("offered_qos_profiles".to_string(), q.to_string());
        }
        let id = self
            .mcap
            .add_channel(schema, topic, "cdr", &metadata)
            .map_err(|e| self.err(e))?;
        self.channels.insert(topic.to_string(), (id, M::TYPE, 0));
        Ok(id)
    }

    /// Writes `message` on `topic` with log time `t` seconds (negative times are written as 0:
    /// MCAP log times are unsigned).
    ///
    /// # Errors
    /// [`BagError::WrongType`] if the topic carries another type, [`BagError::Write`].
    pub fn write<M: Message>(&mut self, topic: &str, t: f64, message: &M) -> Result<(), BagError> {
        let id = self.declare::<M>(topic, None)?;
        let seq = match self.channels.get_mut(topic) {
            Some(c) => {
                c.2 = c.2.wrapping_add(1);
                c.2
            }
            None => 0,
        };
        let ns = if t.is_finite() && t > 0.0 {
            (t * 1e9).round().min(u64::MAX as f64) as u64
        } else {
            0
        };
        let data = message.to_cdr();
        self.mcap
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: id,
                    sequence: seq,
                    log_time: ns,
                    publish_time: ns,
                },
                &data,
            )
            .map_err(|e| self.err(e))
    }

    /// Writes the summary and index and flushes: call once at the end.
    ///
    /// # Errors
    /// [`BagError::Write`].
    pub fn finish(mut self) -> Result<(), BagError> {
        self.mcap.finish().map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let mut inner = self.mcap.into_inner();
        inner
            .flush()
            .map_err(|source| BagError::Io { path, source })
    }
}

/// One message of a bag, still CDR-encoded.
#[derive(Debug, Clone, PartialEq)]
pub struct RawMessage {
    /// Index of the topic in [`Bag::topics`].
    pub topic: usize,
    /// Log time (ns).
    pub log_time: u64,
    /// The CDR payload.
    pub data: Vec<u8>,
}

/// A topic of a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Its name.
    pub name: String,
    /// Its type (`sensor_msgs/msg/Imu`), empty when the channel has no schema.
    pub type_name: String,
    /// Its message encoding (`cdr`).
    pub encoding: String,
    /// Messages on it.
    pub count: usize,
}

/// A bag read into memory, messages in file order.
#[derive(Debug)]
pub struct Bag {
    /// The file.
    pub path: String,
    /// Its topics, in order of first appearance.
    pub topics: Vec<Topic>,
    /// Its messages.
    pub messages: Vec<RawMessage>,
    /// When the file is truncated or corrupt: where and why. Every message before the damage is
    /// in `messages`.
    pub damage: Option<BagError>,
}

/// Reads a whole bag. A file truncated or corrupt part-way is not an error: the messages
/// before the damage are returned and [`Bag::damage`] says where it is.
///
/// # Errors
/// [`BagError::Io`] when the file cannot be read.
pub fn read_bag(path: impl AsRef<Path>) -> Result<Bag, BagError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| BagError::Io {
        path: name.clone(),
        source,
    })?;
    Ok(parse_bag(&bytes, &name))
}

/// Reads a bag held in memory (`name` is used in messages).
pub fn parse_bag(bytes: &[u8], name: &str) -> Bag {
    let mut bag = Bag {
        path: name.to_string(),
        topics: Vec::new(),
        messages: Vec::new(),
        damage: None,
    };
    let mut index: BTreeMap<String, usize> = BTreeMap::new();
    let stream = match mcap::MessageStream::new(bytes) {
        Ok(s) => s,
        Err(e) => {
            bag.damage = Some(BagError::Container {
                path: name.into(),
                after_messages: 0,
                last_time: None,
                reason: e.to_string(),
            });
            return bag;
        }
    };
    for m in stream {
        match m {
            Ok(m) => {
                let topic = m.channel.topic.clone();
                let k = *index.entry(topic.clone()).or_insert_with(|| {
                    bag.topics.push(Topic {
                        name: topic,
                        type_name: m
                            .channel
                            .schema
                            .as_ref()
                            .map(|s| s.name.clone())
                            .unwrap_or_default(),
                        encoding: m.channel.message_encoding.clone(),
                        count: 0,
                    });
                    bag.topics.len() - 1
                });
                if let Some(t) = bag.topics.get_mut(k) {
                    t.count += 1;
                }
                bag.messages.push(RawMessage {
                    topic: k,
                    log_time: m.log_time,
                    data: m.data.into_owned(),
                });
            }
            Err(e) => {
                bag.damage = Some(BagError::Container {
                    path: name.into(),
                    after_messages: bag.messages.len(),
                    last_time: bag.messages.last().map(|m| m.log_time),
                    reason: e.to_string(),
                });
                break;
            }
        }
    }
    bag
}

impl Bag {
    /// The topic named `topic`.
    ///
    /// # Errors
    /// [`BagError::MissingTopic`] listing the bag's topics.
    pub fn topic(&self, topic: &str) -> Result<usize, BagError> {
        self.find(topic).map(|(k, _)| k)
    }

    /// The index and description of `topic`.
    fn find(&self, topic: &str) -> Result<(usize, &Topic), BagError> {
        self.topics
            .iter()
            .enumerate()
            .find(|(_, t)| t.name == topic)
            .ok_or_else(|| BagError::MissingTopic {
                topic: topic.into(),
                available: self
                    .topics
                    .iter()
                    .map(|t| format!("{} ({})", t.name, t.type_name))
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Checks that `topic` carries CDR messages of type `M`.
    ///
    /// # Errors
    /// [`BagError::MissingTopic`], [`BagError::WrongType`] or [`BagError::Unsupported`] (not
    /// CDR).
    pub fn check<M: Message>(&self, topic: &str) -> Result<usize, BagError> {
        let (k, t) = self.find(topic)?;
        if t.encoding != "cdr" {
            return Err(BagError::Unsupported {
                topic: topic.into(),
                reason: format!(
                    "message encoding `{}` (type `{}`): only CDR (ROS 2) is read",
                    t.encoding, t.type_name
                ),
            });
        }
        if t.type_name != M::TYPE {
            return Err(BagError::WrongType {
                topic: topic.into(),
                expected: M::TYPE.into(),
                found: t.type_name.clone(),
            });
        }
        Ok(k)
    }

    /// Every message of `topic`, decoded as `M`, with its log time (s).
    ///
    /// # Errors
    /// As [`Bag::check`], and [`BagError::Decode`] naming the first message that cannot be
    /// decoded.
    pub fn decode<M: Message>(&self, topic: &str) -> Result<Vec<(f64, M)>, BagError> {
        let k = self.check::<M>(topic)?;
        self.messages
            .iter()
            .filter(|m| m.topic == k)
            .enumerate()
            .map(|(i, m)| {
                let time = m.log_time as f64 * 1e-9;
                M::from_cdr(&m.data)
                    .map(|msg| (time, msg))
                    .map_err(|source| BagError::Decode {
                        topic: topic.into(),
                        type_name: M::TYPE.into(),
                        index: i,
                        time,
                        source,
                    })
            })
            .collect()
    }
}
