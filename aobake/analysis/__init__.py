"""The scene analysis of hard cases: which parts are rooms, inside-out solids or open sheets, which
samples are two-sided, and which probe normals point into a solid."""
