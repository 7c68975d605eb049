//! dcomplete-checkpoint
