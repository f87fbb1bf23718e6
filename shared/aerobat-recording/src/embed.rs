//! What a recording carries besides its messages: MCAP metadata records and attachments,
//! and the layout the stack uses for them ([`Embedded`]): the resolved stack config, the
//! vehicle file and the mission file as attachments, the software version and the host as
//! the `aerobat` metadata record. With them a recording copied alone to another machine
//! replays there: the replay rebuilds the services from the embedded copies.

use std::collections::BTreeMap;

/// One MCAP metadata record: a name and a string map.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MetadataRecord {
    /// Record name (the stack writes one, [`Embedded::METADATA`]).
    pub name: String,
    /// Its entries.
    pub entries: BTreeMap<String, String>,
}

/// One MCAP attachment: a named file with its media type.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentRecord {
    /// File name inside the recording, like `aerobat/stack.toml`.
    pub name: String,
    /// Media type, like `application/toml`.
    pub media_type: String,
    /// Log time, ns (the stack uses 0: it belongs to the whole flight).
    pub log_time_ns: u64,
    /// Creation time, ns since the Unix epoch (0 when unknown).
    pub create_time_ns: u64,
    /// The file's bytes.
    pub data: Vec<u8>,
}

/// The stack's embedded copies, found in a recording by name.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Embedded {
    /// The resolved stack config the services ran with (TOML text).
    pub stack_config: Option<String>,
    /// The vehicle file (TOML text).
    pub vehicle: Option<String>,
    /// The start mission file (TOML text), when the stack had one.
    pub mission: Option<String>,
    /// The `aerobat` metadata: software version, git commit, host, original paths.
    pub metadata: BTreeMap<String, String>,
}

impl Embedded {
    /// Name of the stack's metadata record.
    pub const METADATA: &'static str = "aerobat";
    /// Attachment holding the resolved stack config.
    pub const STACK_CONFIG: &'static str = "aerobat/stack.toml";
    /// Attachment holding the vehicle file.
    pub const VEHICLE: &'static str = "aerobat/vehicle.toml";
    /// Attachment holding the mission file.
    pub const MISSION: &'static str = "aerobat/mission.toml";
    /// Media type of the three attachments.
    pub const MEDIA_TYPE: &'static str = "application/toml";

    /// Picks the stack's copies out of a recording's metadata and attachments (the last of
    /// each name wins); an attachment that is not UTF-8 counts as missing.
    pub fn find(metadata: &[MetadataRecord], attachments: &[AttachmentRecord]) -> Self {
        let text = |name: &str| {
            attachments
                .iter()
                .rev()
                .find(|a| a.name == name)
                .and_then(|a| String::from_utf8(a.data.clone()).ok())
        };
        Self {
            stack_config: text(Self::STACK_CONFIG),
            vehicle: text(Self::VEHICLE),
            mission: text(Self::MISSION),
            metadata: metadata
                .iter()
                .rev()
                .find(|m| m.name == Self::METADATA)
                .map(|m| m.entries.clone())
                .unwrap_or_default(),
        }
    }

    /// Whether the stack config and vehicle are there (and the mission, when the config
    /// names one): all a replay needs.
    pub fn is_replayable(&self) -> bool {
        self.stack_config.is_some() && self.vehicle.is_some()
    }

    /// The metadata record and the attachments to write for these copies (`create_time_ns`
    /// on every attachment).
    pub fn records(&self, create_time_ns: u64) -> (MetadataRecord, Vec<AttachmentRecord>) {
        let file = |name: &str, text: &Option<String>| {
            text.as_ref().map(|t| AttachmentRecord {
                name: name.to_owned(),
                media_type: Self::MEDIA_TYPE.to_owned(),
                log_time_ns: 0,
                create_time_ns,
                data: t.as_bytes().to_vec(),
            })
        };
        let attachments = [
            file(Self::STACK_CONFIG, &self.stack_config),
            file(Self::VEHICLE, &self.vehicle),
            file(Self::MISSION, &self.mission),
        ]
        .into_iter()
        .flatten()
        .collect();
        let metadata = MetadataRecord {
            name: Self::METADATA.to_owned(),
            entries: self.metadata.clone(),
        };
        (metadata, attachments)
    }
}
