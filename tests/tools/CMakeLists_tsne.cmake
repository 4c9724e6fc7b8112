# t-SNE and the latents.csv reader (tools/tsne); included from tests/tools/CMakeLists.txt.
rold_add_test(tsne_test
  SOURCES ${CMAKE_CURRENT_LIST_DIR}/tsne_test.cc
  LIBS rold_tsne ${OpenCV_LIBS}
  LABEL tools)
