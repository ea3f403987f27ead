//! Reading a ROS 1 bag: its connections, and its messages in file order, decoded into the
//! ros-adapter's rosrust-generated types after a check of the connection's type and MD5 sum.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};
use rosrust::{Message, RosMsg};

use super::layout::{self, Layout};
use super::ImportError;

/// One connection (a publisher's topic, type and MD5 sum) recorded in the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Connection {
    /// The topic.
    pub topic: String,
    /// The message type, `package/Name`.
    pub msg_type: String,
    /// The MD5 sum of the definition, 32 lowercase hex digits.
    pub md5sum: String,
}

/// An open, checked bag.
pub struct Bag {
    path: PathBuf,
    layout: Layout,
    bag: RosBag,
    connections: BTreeMap<u32, Connection>,
}

/// One message as it comes out of the bag.
pub struct RawMessage<'a> {
    /// Its connection.
    pub connection: &'a Connection,
    /// Its number among the messages of its topic, from 0, in file order.
    pub index: usize,
    /// The serialised message.
    pub data: &'a [u8],
}

fn hex(md5: &[u8; 16]) -> String {
    md5.iter().map(|b| format!("{b:02x}")).collect()
}

impl Bag {
    /// Opens `path`: checks its layout, then reads its connections from the index section.
    pub fn open(path: &Path) -> Result<Bag, ImportError> {
        let layout = layout::check(path)?;
        let bag = RosBag::new(path).map_err(|e| ImportError::io(path, e))?;
        let mut connections = BTreeMap::new();
        for record in bag.index_records() {
            let record = record.map_err(|e| ImportError::Damaged {
                path: path.to_path_buf(),
                offset: layout.index_pos,
                reason: format!("the index section: {e}"),
            })?;
            if let IndexRecord::Connection(c) = record {
                connections.insert(
                    c.id,
                    Connection {
                        topic: c.topic.to_string(),
                        msg_type: c.tp.to_string(),
                        md5sum: hex(&c.md5sum),
                    },
                );
            }
        }
        Ok(Bag {
            path: path.to_path_buf(),
            layout,
            bag,
            connections,
        })
    }

    /// The bag's file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Every topic with its type(s), sorted: `/tf (tf2_msgs/TFMessage), ...`.
    pub fn topic_list(&self) -> String {
        let mut topics: BTreeMap<&str, Vec<&str>> = BTreeMap::new();
        for c in self.connections.values() {
            let types = topics.entry(&c.topic).or_default();
            if !types.contains(&c.msg_type.as_str()) {
                types.push(&c.msg_type);
            }
        }
        if topics.is_empty() {
            return "none".into();
        }
        topics
            .iter()
            .map(|(t, types)| format!("{t} ({})", types.join(", ")))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Whether any connection records `topic`.
    pub fn has_topic(&self, topic: &str) -> bool {
        self.connections.values().any(|c| c.topic == topic)
    }

    /// Checks that every connection of `topic` carries `T` (type name and MD5 sum), or a type
    /// named in `aliases` with `T`'s MD5 sum (the same definition under an older name).
    pub fn check_type<T: Message>(&self, topic: &str, aliases: &[&str]) -> Result<(), ImportError> {
        for c in self.connections.values().filter(|c| c.topic == topic) {
            let named = c.msg_type == T::msg_type() || aliases.contains(&c.msg_type.as_str());
            if !named || c.md5sum != T::md5sum() {
                return Err(ImportError::WrongType {
                    path: self.path.clone(),
                    topic: topic.to_string(),
                    found: format!("{} (MD5 {})", c.msg_type, c.md5sum),
                    expected: format!("{} (MD5 {})", T::msg_type(), T::md5sum()),
                });
            }
        }
        Ok(())
    }

    /// Calls `visit` with every message of the bag, in file order (chunk by chunk; chunks
    /// compressed with bz2 or lz4 are decompressed one at a time). A record the reader refuses
    /// is an error with its offset.
    pub fn for_each(
        &self,
        mut visit: impl FnMut(RawMessage<'_>) -> Result<(), ImportError>,
    ) -> Result<(), ImportError> {
        let mut per_topic: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, record) in self.bag.chunk_records().enumerate() {
            let offset = self.layout.chunk_record_offset(i);
            let damaged = |e: rosbag::Error| ImportError::Damaged {
                path: self.path.clone(),
                offset,
                reason: e.to_string(),
            };
            let ChunkRecord::Chunk(chunk) = record.map_err(damaged)? else {
                continue;
            };
            for message in chunk.messages() {
                let MessageRecord::MessageData(m) = message.map_err(damaged)? else {
                    continue;
                };
                let Some(connection) = self.connections.get(&m.conn_id) else {
                    return Err(ImportError::Damaged {
                        path: self.path.clone(),
                        offset,
                        reason: format!(
                            "a message of connection {} that the index does not list",
                            m.conn_id
                        ),
                    });
                };
                let n = per_topic.entry(&connection.topic).or_insert(0);
                let index = *n;
                *n += 1;
                visit(RawMessage {
                    connection,
                    index,
                    data: m.data,
                })?;
            }
        }
        Ok(())
    }

    /// Decodes `raw` as `T` (its connection's type was checked with [`Bag::check_type`]);
    /// every byte must be used.
    pub fn decode<T: RosMsg>(&self, raw: &RawMessage<'_>) -> Result<T, ImportError> {
        let mut rest = raw.data;
        let fail = |reason: String| ImportError::Decode {
            path: self.path.clone(),
            topic: raw.connection.topic.clone(),
            index: raw.index,
            reason,
        };
        let msg = T::decode(&mut rest).map_err(|e| fail(e.to_string()))?;
        if !rest.is_empty() {
            return Err(fail(format!("{} bytes left after the message", rest.len())));
        }
        Ok(msg)
    }
}
