//! dcomplete-sparse
