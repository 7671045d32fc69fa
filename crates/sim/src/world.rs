//! The seabed: relief, albedo texture, mussel colonies.
