//! Tables opened from disk (feature `std`).
//!
//! Why it is built this way: a table is read in place, so the natural
//! backing is a read-only memory map; [`TableFile::open`] maps the file,
//! validates it and checks its hash once, and [`TableFile::table`] then hands
//! out a [`Table`] over the map without re-validating. [`TableFile::read`] is
//! the same over an owned buffer, for platforms or callers that prefer not to
//! map.
//!
//! The rule that keeps the map sound: **never modify a table file that may be
//! mapped.** Changing or truncating a mapped file under a reader is undefined
//! behaviour (bytes that were validated could change; a truncation faults).
//! The compiler never writes a table in place: it writes a temporary file and
//! renames it over the final name, which leaves existing maps of the old file
//! intact. Tools that copy tables should do the same.

use std::fs::File;
use std::path::Path;
use std::vec::Vec;

use crate::table::{Layout, Table, TableError, PREAMBLE_LEN};

/// Why a table file could not be opened.
#[derive(Debug)]
pub enum OpenError {
    Io(std::io::Error),
    Table(TableError),
}

impl core::fmt::Display for OpenError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            OpenError::Io(e) => write!(f, "cannot read table: {e}"),
            OpenError::Table(e) => write!(f, "invalid table: {e}"),
        }
    }
}

impl std::error::Error for OpenError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            OpenError::Io(e) => Some(e),
            OpenError::Table(e) => Some(e),
        }
    }
}

impl From<std::io::Error> for OpenError {
    fn from(e: std::io::Error) -> OpenError {
        OpenError::Io(e)
    }
}

impl From<TableError> for OpenError {
    fn from(e: TableError) -> OpenError {
        OpenError::Table(e)
    }
}

enum Backing {
    Mapped(memmap2::Mmap),
    Owned(Vec<u8>),
}

impl Backing {
    fn bytes(&self) -> &[u8] {
        match self {
            Backing::Mapped(m) => m,
            Backing::Owned(v) => v,
        }
    }
}

/// A validated, hash-checked table file.
pub struct TableFile {
    backing: Backing,
    layout: Layout,
}

/// The only unsafe code of the crate.
#[allow(unsafe_code)]
mod map {
    /// Maps `file` read-only.
    pub(super) fn map_readonly(file: &std::fs::File) -> std::io::Result<memmap2::Mmap> {
        // SAFETY: the mapping is only read, through `&[u8]`. Soundness needs
        // the file not to be modified or truncated while mapped; table files
        // are immutable by the project's rule (written to a temporary name,
        // fsynced, renamed into place; never rewritten), see the module docs.
        unsafe { memmap2::Mmap::map(file) }
    }
}

impl TableFile {
    /// Maps `path`, validates it and verifies its content hash.
    pub fn open(path: impl AsRef<Path>) -> Result<TableFile, OpenError> {
        let file = File::open(path.as_ref())?;
        let len = file.metadata()?.len();
        if len < PREAMBLE_LEN as u64 {
            // Too short to be a table; also avoids mapping an empty file.
            let mut bytes = Vec::new();
            std::io::Read::read_to_end(&mut &file, &mut bytes)?;
            return TableFile::from_vec(bytes);
        }
        let map = map::map_readonly(&file)?;
        TableFile::from_backing(Backing::Mapped(map))
    }

    /// Reads `path` into memory, validates it and verifies its content hash.
    pub fn read(path: impl AsRef<Path>) -> Result<TableFile, OpenError> {
        TableFile::from_vec(std::fs::read(path.as_ref())?)
    }

    /// Validates an owned buffer and verifies its content hash.
    pub fn from_vec(bytes: Vec<u8>) -> Result<TableFile, OpenError> {
        TableFile::from_backing(Backing::Owned(bytes))
    }

    fn from_backing(backing: Backing) -> Result<TableFile, OpenError> {
        let layout = Table::layout_of(backing.bytes())?;
        let file = TableFile { backing, layout };
        file.table().verify_hash()?;
        Ok(file)
    }

    /// The table, read in place.
    pub fn table(&self) -> Table<'_> {
        Table::assemble(self.backing.bytes(), &self.layout)
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        self.backing.bytes()
    }

    /// Whether the table is memory-mapped (rather than read into memory).
    pub fn is_mapped(&self) -> bool {
        matches!(self.backing, Backing::Mapped(_))
    }
}
