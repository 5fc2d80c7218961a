//! The name of one run: every process of a run carries it, every transport
//! namespaces the run's channels by it, and a peer of another run is refused.

/// Longest run id.
pub const MAX_RUN_ID_LEN: usize = 32;

/// Largest `max_actors` (and `max_eval_actors`) accepted.
pub const MAX_ACTORS: u32 = 1024;

/// Name of one run: 1..=32 characters of `[A-Za-z0-9_-]`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RunId(String);

/// A string that is not a valid [`RunId`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RunIdError {
    /// The id is empty.
    #[error("run id is empty; use 1..=32 characters of A-Z a-z 0-9 _ -")]
    Empty,
    /// The id is too long.
    #[error("run id {id:?} has {len} characters; at most {MAX_RUN_ID_LEN} are allowed")]
    TooLong {
        /// The id.
        id: String,
        /// Its length.
        len: usize,
    },
    /// The id contains a character outside `[A-Za-z0-9_-]`.
    #[error("run id {id:?} contains {ch:?}; only A-Z a-z 0-9 _ - are allowed")]
    Character {
        /// The id.
        id: String,
        /// The first bad character.
        ch: char,
    },
}

impl RunId {
    /// Validates `id`.
    pub fn new(id: &str) -> Result<Self, RunIdError> {
        if id.is_empty() {
            return Err(RunIdError::Empty);
        }
        if let Some(ch) = id.chars().find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-')) {
            return Err(RunIdError::Character { id: id.to_owned(), ch });
        }
        if id.len() > MAX_RUN_ID_LEN {
            return Err(RunIdError::TooLong { id: id.to_owned(), len: id.len() });
        }
        Ok(Self(id.to_owned()))
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl core::fmt::Display for RunId {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.0)
    }
}

impl core::str::FromStr for RunId {
    type Err = RunIdError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::new(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_validated() {
        assert!(RunId::new("run_1-a").is_ok());
        assert_eq!(RunId::new(""), Err(RunIdError::Empty));
        assert_eq!(RunId::new("a.b"), Err(RunIdError::Character { id: "a.b".into(), ch: '.' }));
        assert_eq!(RunId::new("a/b"), Err(RunIdError::Character { id: "a/b".into(), ch: '/' }));
        let long = "x".repeat(33);
        assert_eq!(RunId::new(&long), Err(RunIdError::TooLong { id: long.clone(), len: 33 }));
        assert!(RunId::new(&long[..32]).is_ok());
    }
}
