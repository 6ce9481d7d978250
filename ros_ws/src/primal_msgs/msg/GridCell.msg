# A cell of the map's OccupancyGrid, in the map frame.
# x is the column, y the row, both counted from the map origin (bottom-left);
# the cell's value in OccupancyGrid.data is data[y * width + x].
int32 x
int32 y
