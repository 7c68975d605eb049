//! dcomplete-io
